"""Meta-prior regulation (method.md section 3): two-threshold hysteresis with a temperature.

After ER at step t, E_r(t) (the window-mean reconstruction error, ERResult.recon_error_avg)
decides the meta-prior of the NEXT step (same value on both layers):

    P(w_{t+1} = w_H | w_t = w_L) = sigmoid( (Thr_L - E_r(t)) / Temp )
    P(w_{t+1} = w_L | w_t = w_H) = sigmoid( (E_r(t) - Thr_H) / Temp )

One transition is sampled per step from a seeded numpy Generator. Policies: ``adaptive``
(the rule above), ``fixed-high`` and ``fixed-low`` (baselines, w never changes), and
``graded`` (beyond the study: a continuum of w between w_L and w_H, see
``graded_meta_prior``).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from torobo_sim.errors import UserError

POLICIES = ("adaptive", "fixed-high", "fixed-low", "graded")


@dataclass(frozen=True)
class RegulationParams:
    w_high: float
    w_low: float
    thr_low: float
    thr_high: float
    temp: float
    w_initial: str = "high"  # 'high' or 'low'

    def __post_init__(self):
        if self.w_initial not in ("high", "low"):
            raise UserError(f"w_initial must be 'high' or 'low', got {self.w_initial!r}")
        if not self.temp > 0:
            raise UserError(f"temp must be > 0, got {self.temp}")


TASK12 = RegulationParams(w_high=1.0, w_low=0.01, thr_low=0.0005, thr_high=0.040, temp=0.005)
TASK3 = RegulationParams(w_high=1.0, w_low=0.001, thr_low=0.005, thr_high=0.040, temp=0.001)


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


def graded_meta_prior(e_r: float, p: RegulationParams) -> float:
    """Graded policy, deterministic and without hysteresis (method.md section 8, "a continuum"):

        log w_{t+1} = log w_L + (log w_H - log w_L) * sigmoid( (Thr_M - E_r(t)) / Temp ),
        Thr_M = (Thr_L + Thr_H) / 2

    w moves smoothly in log space from w_H (E_r well below Thr_M) to w_L (well above)."""
    s = sigmoid((0.5 * (p.thr_low + p.thr_high) - e_r) / p.temp)
    return math.exp(math.log(p.w_low) + (math.log(p.w_high) - math.log(p.w_low)) * s)


def regime_threshold(p: RegulationParams) -> float:
    """The w that separates the high-w from the low-w regime: sqrt(w_H * w_L)."""
    return math.sqrt(p.w_high * p.w_low)


class MetaPriorRegulator:
    """``.w`` is the meta-prior for the current step; ``.update(E_r)`` returns the next step's."""

    def __init__(self, params: RegulationParams, policy: str = "adaptive", seed: int = 0):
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

    @property
    def w(self) -> float:
        return self._w

    @property
    def regime(self) -> str:
        return "high" if self.high else "low"

    def update(self, e_r: float) -> float:
        """Sample the transition from E_r(t); returns (and becomes) the w of step t+1."""
        if not math.isfinite(e_r):
            raise UserError(f"E_r must be finite, got {e_r}")
        if self.policy == "adaptive":
            u = self.rng.random()
            if self.high:
                if u < p_high_to_low(e_r, self.params):
                    self.high = False
            elif u < p_low_to_high(e_r, self.params):
                self.high = True
            self._w = self.params.w_high if self.high else self.params.w_low
        elif self.policy == "graded":
            self._w = graded_meta_prior(e_r, self.params)
            self.high = self._w >= regime_threshold(self.params)
        return self.w
