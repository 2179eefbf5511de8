"""What the human intends, per network step: an array (T, 4) of normalised observed-joint
angles (the intended posture at the end of each step), NaN rows where the human lets go.

Modes: ``none_plan`` (free generation), ``primitive_plan`` (one fixed primitive),
``schedule_plan`` (a schedule of primitives, e.g. a task protocol), ``less_constrained_plan``
(Task 3 / kinesthetic teaching). Deterministic under their seeds.
"""

from __future__ import annotations

import numpy as np

from torobo_sim.motion.primitives import PERIOD, check_primitive, less_constrained_trajectory, primitive_at

LESS_CONSTRAINED = "less_constrained"


def none_plan(n_steps: int) -> np.ndarray:
    return np.full((n_steps, 4), np.nan)


def primitive_plan(name: str, n_steps: int, amplitude: float = 1.0, start_phase: float = 0.0) -> np.ndarray:
    """One primitive, phase advancing 1/PERIOD per step: row j = P((j + 1) / PERIOD)."""
    check_primitive(name)
    phase = start_phase + (np.arange(n_steps) + 1.0) / PERIOD
    return primitive_at(name, phase, amplitude)


def schedule_plan(primitives, seed: int = 0) -> tuple[np.ndarray, np.ndarray]:
    """Plan for a per-step list of imposed primitives ('' = let go, 'A'-'D', or
    ``LESS_CONSTRAINED``). Each run of equal entries starts its primitive at phase 0; a
    less-constrained run uses ``less_constrained_trajectory(len, seed + index_of_run)``.
    Returns ``(plan (T, 4), labels (T,))`` with labels the primitive actually performed."""
    primitives = list(primitives)
    n = len(primitives)
    plan = none_plan(n)
    labels = np.array([""] * n, dtype=object)
    start, run_index = 0, 0
    while start < n:
        name = primitives[start]
        end = start
        while end < n and primitives[end] == name:
            end += 1
        if name == LESS_CONSTRAINED:
            x, lab, _ = less_constrained_trajectory(end - start, seed + run_index)
            plan[start:end], labels[start:end] = x, lab
        elif name:
            plan[start:end] = primitive_plan(name, end - start)
            labels[start:end] = name
        start, run_index = end, run_index + 1
    return plan, labels.astype(str)


def less_constrained_plan(n_steps: int, seed: int) -> tuple[np.ndarray, np.ndarray]:
    x, labels, _ = less_constrained_trajectory(n_steps, seed)
    return x, labels
