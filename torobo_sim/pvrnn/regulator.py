"""Meta-prior regulation (docs/pvrnn.md, "Meta-prior regulation"): two-threshold
hysteresis with a temperature.

After ER at step t, E_r(t) (the window-mean reconstruction error, ERResult.recon_error_avg)
decides the meta-prior of the NEXT step (same value on both layers):

    P(w_{t+1} = w_H | w_t = w_L) = sigmoid( (Thr_L - E_r(t)) / Temp )
    P(w_{t+1} = w_L | w_t = w_H) = sigmoid( (E_r(t) - Thr_H) / Temp )

One transition is sampled per step from a seeded numpy Generator. Policies: ``adaptive``
(the rule above), ``fixed-high`` and ``fixed-low`` (baselines, w never changes), and
``graded`` (beyond the study: a continuum of w between w_L and w_H, see
``graded_meta_prior``).

Three options the study's rule lacks, off by default (see ``RegulationParams``):

- ``slope_gain`` and ``slope_steps``: the rule reads the trend-corrected error
  ``trend_signal`` (E_r plus a gain times its change over the last ``slope_steps`` steps)
  instead of E_r, so a rising error can switch to low w before the level alone would; the
  family that ``torobo-sim learn-policy`` searches (thresholds, temperature, slope gain);
- ``min_dwell`` (refractory steps): no transition is sampled until the current regime has
  lasted that many steps;
- ``er_signal = "online"``: the regulator reads ``online_window_error``, the window mean of
  each step's reconstruction error as it was when that step was the newest, instead of the
  window re-fitted under the current w (``"refit"``, the study's E_r).

The parameter values of a task live in its task file (``tasks/*.toml``, [regulation]).
"""

from __future__ import annotations

import math
from collections import deque

import numpy as np

from torobo_sim.errors import UserError
from torobo_sim.params import ER_SIGNALS, RegulationParams
from torobo_sim import regime as regimes
from torobo_sim.policies import POLICIES

# The [regulation] section: its fields and the typed value live in ``torobo_sim.params``.


def sigmoid(u: float) -> float:
    """sigmoid(u) = 1 / (1 + exp(-u)), numerically stable for large |u|."""
    if u >= 0:
        return 1.0 / (1.0 + math.exp(-u))
    e = math.exp(u)
    return e / (1.0 + e)


def p_low_to_high(e_r: float, p: RegulationParams) -> float:
    """P(w_{t+1} = w_H | w_t = w_L) = sigmoid( (Thr_L - E_r(t)) / Temp )."""
    return sigmoid((p.thr_low - e_r) / p.temp)


def p_high_to_low(e_r: float, p: RegulationParams) -> float:
    """P(w_{t+1} = w_L | w_t = w_H) = sigmoid( (E_r(t) - Thr_H) / Temp )."""
    return sigmoid((e_r - p.thr_high) / p.temp)


def graded_log_meta_prior(e_r: float, p: RegulationParams) -> float:
    """Graded policy, deterministic and without hysteresis (beyond the study: a continuum of w):

        log w_{t+1} = log w_L + (log w_H - log w_L) * sigmoid( (Thr_M - E_r(t)) / Temp ),
        Thr_M = (Thr_L + Thr_H) / 2

    log w moves smoothly from log w_H (E_r well below Thr_M) to log w_L (well above)."""
    s = sigmoid((0.5 * (p.thr_low + p.thr_high) - e_r) / p.temp)
    return math.log(p.w_low) + (math.log(p.w_high) - math.log(p.w_low)) * s


def meta_prior_from_log(log_w: float, p: RegulationParams) -> float:
    """w = exp(clip(log w, log w_L, log w_H)), exactly w_L or w_H at (or beyond) the bounds."""
    if log_w <= math.log(p.w_low):
        return float(p.w_low)
    if log_w >= math.log(p.w_high):
        return float(p.w_high)
    return math.exp(log_w)


def graded_meta_prior(e_r: float, p: RegulationParams) -> float:
    """The graded policy's w_{t+1} = exp(``graded_log_meta_prior``)."""
    return meta_prior_from_log(graded_log_meta_prior(e_r, p), p)


def trend_signal(e_r: float, e_r_past: float, p: RegulationParams) -> float:
    """u(t) = E_r(t) + g * (E_r(t) - E_r(t - D)), g = slope_gain, D = slope_steps; E_r(t - D)
    is the oldest signal kept when fewer than D steps have passed (u = E_r at the first step).
    With g = 0, u = E_r: the study's rule."""
    return e_r + p.slope_gain * (e_r - e_r_past)


def online_window_error(newest_errors) -> float:
    """E_r^online(t) = (1/T) sum_{tau = t-T+1 .. t} ||X_tau - X_bar_tau^(tau)||^2: the window
    mean of each step's reconstruction error as ER left it when that step was the newest
    (X_bar_tau^(tau)), so a change of w does not re-fit the past."""
    return float(np.mean(newest_errors))


class ErrorSignal:
    """The E_r a regulator reads at step t: ``read(E_r, e_t)`` returns the re-fitted window
    mean E_r(t) itself (``er_signal = "refit"``, the study's) or ``online_window_error`` of the
    newest-step errors e_t seen so far (``"online"``, over the last ``window`` steps, the task's
    T_W; only the online signal needs it)."""

    def __init__(self, er_signal: str, window: int | None = None):
        if er_signal not in ER_SIGNALS:
            raise UserError(f"regulation er_signal = {er_signal!r}: expected one of {', '.join(ER_SIGNALS)}")
        if er_signal == "online" and window is None:
            raise UserError("regulation er_signal = 'online' needs the window T_W it averages over")
        self.er_signal = er_signal
        self._newest = deque(maxlen=None if window is None else int(window))

    def read(self, e_r: float, recon_error: float | None = None) -> float:
        if not math.isfinite(e_r):
            raise UserError(f"E_r must be finite, got {e_r}")
        if self.er_signal == "online":
            if recon_error is None:
                raise UserError("er_signal = 'online' needs the newest step's reconstruction error")
            self._newest.append(float(recon_error))
            return online_window_error(self._newest)
        return float(e_r)


class MetaPriorRegulator:
    """``.w`` is the meta-prior for the current step; ``.update(E_r, e_t)`` returns the next
    step's, ``.p_switch`` the transition probability it used and ``.signal`` the E_r it read.
    ``.decide(signal)`` is update's second half: the rule applied to an E_r already read
    (what a policy of the Gymnasium meta-prior environment sees); ``.log_w`` is log w, exact
    for the graded policy.

    ``window``: T_W (``InferenceParams.window``), needed by ``er_signal = "online"`` only."""

    def __init__(self, params: RegulationParams, policy: str = "adaptive", seed: int = 0, window: int | None = None):
        if policy not in POLICIES:
            raise UserError(f"unknown meta-prior policy {policy!r}: expected one of {', '.join(POLICIES)}")
        self.params, self.policy, self.seed = params, policy, int(seed)
        self.rng = np.random.default_rng(seed)
        if policy == "fixed-high":
            self.high = True
        elif policy == "fixed-low":
            self.high = False
        else:
            self.high = params.w_initial == "high"
        self._w = params.w_high if self.high else params.w_low
        self._log_w = math.log(self._w)
        self.dwell = 0  # steps the current regime has lasted
        self.p_switch = 0.0
        self.signal = float("nan")
        self._signal = ErrorSignal(params.er_signal, window)
        self._past = deque(maxlen=params.slope_steps + 1)  # E_r(t - D) .. E_r(t)

    @property
    def w(self) -> float:
        return self._w

    @property
    def log_w(self) -> float:
        return self._log_w

    @property
    def regime(self) -> str:
        return regimes.name(self.high)

    def update(self, e_r: float, recon_error: float | None = None) -> float:
        """Sample the transition from E_r(t) (``e_r``, the re-fitted window mean) or, with
        ``er_signal = "online"``, from ``online_window_error`` of the newest-step errors
        ``recon_error``; with a ``slope_gain``, from its ``trend_signal`` (``decide``). Returns
        (and becomes) the w of step t+1; ``.signal`` is the value the rule read."""
        return self.decide(self._signal.read(e_r, recon_error))

    def decide(self, signal: float) -> float:
        """The rule on the E_r it reads (``signal``; with a ``slope_gain``, on its
        ``trend_signal``): returns (and becomes) the w of step t+1."""
        if not math.isfinite(signal):
            raise UserError(f"E_r must be finite, got {signal}")
        self._past.append(float(signal))
        if self.params.slope_gain:
            signal = trend_signal(signal, self._past[0], self.params)
        self.signal = float(signal)
        e_r = self.signal
        was_high = self.high
        self.dwell += 1
        if self.policy == "adaptive":
            self.p_switch = p_high_to_low(e_r, self.params) if self.high else p_low_to_high(e_r, self.params)
            if self.dwell < self.params.min_dwell:
                self.p_switch = 0.0
            u = self.rng.random()
            if u < self.p_switch:
                self.high = not self.high
            self._w = self.params.w_high if self.high else self.params.w_low
            self._log_w = math.log(self._w)
        elif self.policy == "graded":
            self._log_w = graded_log_meta_prior(e_r, self.params)
            self._w = meta_prior_from_log(self._log_w, self.params)
            self.high = regimes.is_high(self._w, self.params.w_high, self.params.w_low)
            self.p_switch = float(self.high != was_high)
        if self.high != was_high:
            self.dwell = 0
        return self.w
