"""Which time steps count: regime labels and the exclusion rules of docs/method.md, section 7."""

from __future__ import annotations

import numpy as np

from torobo_sim.regime import NAMES as REGIMES, is_high

# Steps dropped after each meta-prior transition (the first steps under the new w).
SETTLE_STEPS = 5


def run_regimes(run) -> np.ndarray:
    """(n,) bool: each step of a run (``analysis.inputs.Run``) high-w (``regime.is_high``)."""
    return is_high(run.log.steps["w"], run.w_high, run.w_low)


def run_samples(run) -> tuple[np.ndarray, np.ndarray]:
    """(high, keep) of a run: each step's regime (``run_regimes``) and whether it enters the
    summaries (``summary_mask`` under the run's ``structured`` flag, from its metadata)."""
    high = run_regimes(run)
    return high, summary_mask(run.log.steps["phase"], high, run.structured)


def transition_steps(regime: np.ndarray) -> np.ndarray:
    """Steps t at which a new regime (or, given w, a new meta-prior) becomes active:
    x_t != x_{t-1} (t >= 1)."""
    regime = np.asarray(regime)
    return np.flatnonzero(regime[1:] != regime[:-1]) + 1


def after_transition(regime: np.ndarray, settle: int = SETTLE_STEPS) -> np.ndarray:
    """True for the first ``settle`` steps under each new regime: t0 .. t0 + settle - 1
    for every transition step t0 (the window is cut short by the next transition)."""
    n = len(regime)
    mask = np.zeros(n, dtype=bool)
    for t0 in transition_steps(regime):
        mask[t0:min(n, t0 + settle)] = True
    return mask


def summary_mask(phase: np.ndarray, regime: np.ndarray, structured: bool, settle: int = SETTLE_STEPS) -> np.ndarray:
    """Steps that enter the summaries, given each step's regime (``regime.is_high``; w itself for
    two-valued policies gives the same transitions).

    Structured tasks (a schedule with free segments, as the study's Tasks 1 and 2; a log
    records it as ``structured``): phase == 'interaction' and not within the first ``settle``
    steps after a meta-prior transition. Others (continuous guidance, as Task 3): every step."""
    n = len(regime)
    if not structured:
        return np.ones(n, dtype=bool)
    return (np.asarray(phase) == "interaction") & ~after_transition(regime, settle)


# A bounce-back: an H->L transition within this many steps after an L->H transition.
BOUNCE_STEPS = 2
# The regime criteria (the calibration accepts a set by them; the reports check each run):
# a median dwell of at least DWELL_MIN steps in each regime, bounce-backs under BOUNCE_MAX of
# the H->L transitions (at most, in the reports).
DWELL_MIN = 10
BOUNCE_MAX = 0.10


def regime_dwells(high: np.ndarray) -> dict:
    """Dwell times (steps) of each regime: the lengths of the maximal runs of equal regime,
    the run's first and last (cut short by its start and end) included.
    Returns {"high": array, "low": array}."""
    high = np.asarray(high, dtype=bool)
    if high.size == 0:
        return {"high": np.zeros(0, int), "low": np.zeros(0, int)}
    edges = np.concatenate([[0], transition_steps(high), [high.size]])
    lengths, first = np.diff(edges), high[edges[:-1]]
    return {"high": lengths[first], "low": lengths[~first]}


def bounce_backs(high: np.ndarray, within: int = BOUNCE_STEPS) -> tuple[int, int]:
    """(bounce-backs, H->L transitions): a bounce-back is an H->L transition at step t whose
    high-w regime began with an L->H transition at t' with t - t' <= ``within``."""
    high = np.asarray(high, dtype=bool)
    steps = transition_steps(high)
    to_low = [t for t in steps if not high[t]]
    to_high = set(int(t) for t in steps if high[t])
    bounces = sum(any((t - d) in to_high for d in range(1, within + 1)) for t in to_low)
    return int(bounces), len(to_low)


def dwell_statistics(high: np.ndarray) -> dict:
    """Median dwell per regime (None where a regime never occurs), the transition counts and
    the bounce-back fraction (None without H->L transitions) of one run."""
    d = regime_dwells(high)
    bounces, to_low = bounce_backs(high)
    return {"median_dwell_high": float(np.median(d["high"])) if d["high"].size else None,
            "median_dwell_low": float(np.median(d["low"])) if d["low"].size else None,
            "n_high_to_low": to_low, "n_transitions": int(len(transition_steps(high))),
            "n_bounce_backs": bounces, "bounce_fraction": bounces / to_low if to_low else None}


def regime_means(values, high: np.ndarray, keep: np.ndarray | None = None) -> dict:
    """The one per-regime mean of the package: for each regime, the mean of the finite
    ``values`` at the kept steps of that regime (None where there is none) and their count.
    Returns {"high": (mean, n), "low": (mean, n)}."""
    v = np.asarray(values, dtype=float)
    keep = np.ones(v.shape[0], dtype=bool) if keep is None else np.asarray(keep, dtype=bool)
    out = {}
    for regime, mask in (("high", keep & high), ("low", keep & ~high)):
        x = v[mask]
        x = x[np.isfinite(x)]
        out[regime] = (float(x.mean()) if x.size else None, int(x.size))
    return out


def interaction_mean(steps: dict, field: str) -> float | None:
    """Mean of the finite values of ``steps[field]`` over the interaction steps (None where
    there is none, or the log lacks the field)."""
    if field not in steps:
        return None
    inter = np.asarray(steps["phase"]) == "interaction"
    return regime_means(steps[field], np.ones(inter.size, bool), inter)["high"][0]


def free_low_w_origin(phase, high) -> dict | None:
    """Where a run's low-w time in free generation comes from (None: no free-generation steps).

    The free-generation steps fall into segments, maximal runs of consecutive "free" steps. A
    segment [a, b) that opens under low w (not high[a]: the regime the preceding interaction
    left) carries low w over until its first high-w step f (f = b when w never returns):

        carried  = (sum over segments opening at low w of (f - a)) / N_free
        entered  = (low-w free steps not carried over) / N_free

    so that carried + entered is the free-generation low-w share (``low_w_fraction_by_phase``).
    An entered step is low w that began inside free generation, where nobody touches the robot;
    a carried step is the time the regulator takes to return to high w once the human has let
    go. Also: ``segments``, the number of free segments, ``low_starts``, how many of them open
    at low w, and ``carry_steps``, the mean of f - a over those (None when none does)."""
    free = np.asarray(phase) == "free"
    high = np.asarray(high, dtype=bool)
    n_free = int(free.sum())
    if n_free == 0:
        return None
    edges = np.flatnonzero(np.diff(np.concatenate([[0], free.astype(np.int8), [0]])))
    carried = []
    for a, b in zip(edges[::2], edges[1::2]):
        if not high[a]:
            up = np.flatnonzero(high[a:b])
            carried.append(int(up[0]) if up.size else int(b - a))
    low_free = int((free & ~high).sum())
    return {"carried": sum(carried) / n_free, "entered": (low_free - sum(carried)) / n_free,
            "segments": int(edges.size // 2), "low_starts": len(carried),
            "carry_steps": float(np.mean(carried)) if carried else None}
