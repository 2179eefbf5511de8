"""Which time steps count: regime labels and the exclusion rules of method.md section 7."""

from __future__ import annotations

import numpy as np

# Tasks whose summaries use interaction periods only (they have free-generation segments).
STRUCTURED_TASKS = ("task1", "task2")
# Steps dropped after each meta-prior transition (the first steps under the new w).
SETTLE_STEPS = 5
REGIMES = ("high", "low")


def high_w(w: np.ndarray, w_high: float) -> np.ndarray:
    """Regime label of each step: high-w where the active meta-prior equals w_H, else low-w."""
    return np.isclose(np.asarray(w, dtype=float), float(w_high), rtol=1e-9, atol=0.0)


def transition_steps(w: np.ndarray) -> np.ndarray:
    """Steps t at which a new meta-prior becomes active: w_t != w_{t-1} (t >= 1)."""
    w = np.asarray(w, dtype=float)
    return np.flatnonzero(w[1:] != w[:-1]) + 1


def after_transition(w: np.ndarray, settle: int = SETTLE_STEPS) -> np.ndarray:
    """True for the first ``settle`` steps under each new meta-prior: t0 .. t0 + settle - 1
    for every transition step t0 (the window is cut short by the next transition)."""
    n = len(w)
    mask = np.zeros(n, dtype=bool)
    for t0 in transition_steps(w):
        mask[t0:min(n, t0 + settle)] = True
    return mask


def summary_mask(task: str, phase: np.ndarray, w: np.ndarray, settle: int = SETTLE_STEPS) -> np.ndarray:
    """Steps that enter the summaries.

    Tasks 1 and 2: phase == 'interaction' and not within the first ``settle`` steps after a
    meta-prior transition. Task 3 (continuous guidance, no schedule): every step."""
    n = len(w)
    if task not in STRUCTURED_TASKS:
        return np.ones(n, dtype=bool)
    return (np.asarray(phase) == "interaction") & ~after_transition(w, settle)
