"""Which time steps count: regime labels and the exclusion rules of method.md section 7."""

from __future__ import annotations

import numpy as np

# Tasks whose summaries use interaction periods only (they have free-generation segments).
STRUCTURED_TASKS = ("task1", "task2")
# Steps dropped after each meta-prior transition (the first steps under the new w).
SETTLE_STEPS = 5
REGIMES = ("high", "low")


def high_w(w: np.ndarray, w_high: float, w_low: float | None = None) -> np.ndarray:
    """Regime label of each step. Two-valued policies: high-w where the active meta-prior
    equals w_H, else low-w. With ``w_low`` (needed for the graded policy's continuum of w):
    high-w where w >= sqrt(w_H * w_L), the same labels for two-valued runs."""
    w = np.asarray(w, dtype=float)
    if w_low is None:
        return np.isclose(w, float(w_high), rtol=1e-9, atol=0.0)
    return w >= np.sqrt(float(w_high) * float(w_low))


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


def summary_mask(task: str, phase: np.ndarray, regime: np.ndarray, settle: int = SETTLE_STEPS) -> np.ndarray:
    """Steps that enter the summaries, given each step's regime (``high_w``; w itself for
    two-valued policies gives the same transitions).

    Tasks 1 and 2: phase == 'interaction' and not within the first ``settle`` steps after a
    meta-prior transition. Task 3 (continuous guidance, no schedule): every step."""
    n = len(regime)
    if task not in STRUCTURED_TASKS:
        return np.ones(n, dtype=bool)
    return (np.asarray(phase) == "interaction") & ~after_transition(regime, settle)
