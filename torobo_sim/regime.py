"""The regime of a step, the package's one definition: a step is high-w where its meta-prior
w >= sqrt(w_H * w_L), else low-w (``threshold``, ``is_high``), with the regime names and the
colours every viewer draws them in (figures, replay, video, the log's Foxglove scene, live).

The rule needs both w_H and w_L. Every log records them (``[regulation]`` in its run
metadata; ``RegulationParams`` requires both), so a reader that cannot find w_L has a log
it cannot label and refuses it (``bounds``); no second rule guesses the regime from w_H
alone. For the two-valued policies (adaptive, fixed-high, fixed-low) the rule labels w = w_H
high and w = w_L low; for the graded policy it splits the continuum at its midpoint in log w.

Depends on numpy and math only.
"""

from __future__ import annotations

import numpy as np

HIGH, LOW = "high", "low"
NAMES = (HIGH, LOW)
# high-w green, low-w orange (matplotlib's tab:green and tab:orange)
RGB = {HIGH: (44, 160, 44), LOW: (255, 127, 14)}
HEX = {HIGH: "#2ca02c", LOW: "#ff7f0e"}


def threshold(w_high: float, w_low: float) -> float:
    """The w that separates the regimes, the midpoint of w_L and w_H in log w:

        w* = sqrt(w_H * w_L)
    """
    return (float(w_high) * float(w_low)) ** 0.5


def is_high(w, w_high: float, w_low: float):
    """High-w where w >= w* = sqrt(w_H * w_L) (``threshold``): a bool for a scalar w, a bool
    array for an array of w."""
    w_star = threshold(w_high, w_low)
    if np.ndim(w) == 0:
        return bool(float(w) >= w_star)
    return np.asarray(w, dtype=float) >= w_star


def name(high: bool) -> str:
    """'high' or 'low'."""
    return HIGH if high else LOW


def name_of(w: float, w_high: float, w_low: float) -> str:
    """The regime name of one w (``is_high``)."""
    return name(is_high(w, w_high, w_low))


def names(w, w_high: float, w_low: float) -> np.ndarray:
    """(n,) the regime name of each w."""
    return np.where(is_high(np.asarray(w, dtype=float), w_high, w_low), HIGH, LOW)


def bounds(regulation) -> tuple[float, float]:
    """(w_H, w_L) of a run's ``[regulation]`` settings (a dict, as logged); a ValueError naming
    what is missing when they are not both there as numbers."""
    if not isinstance(regulation, dict) or "w_high" not in regulation or "w_low" not in regulation:
        raise ValueError("its [regulation] lacks w_high/w_low, so its steps have no regime")
    try:
        return float(regulation["w_high"]), float(regulation["w_low"])
    except (TypeError, ValueError):
        raise ValueError(f"its [regulation] w_high = {regulation['w_high']!r}, w_low = {regulation['w_low']!r}: "
                         "expected numbers") from None
