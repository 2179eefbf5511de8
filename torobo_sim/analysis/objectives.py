"""The two objectives a regulation policy trades off, per run, from its log (Tasks 1 and 2,
which have free-generation phases); ``torobo-sim learn-policy`` optimises their sum
``objective`` and ``docs/learned_policy.md`` explains them.

- **conflict**: the mean excess torque over the interaction steps (N*m): how much the robot
  fights the human while it is guided.
- **autonomy loss**: how far the motion the robot executes in free generation (nobody touches
  it) is from the behaviour it learned, the training PFSM, by the model-quality measures of
  ``torobo_sim.motion.quality``: the executed joint angles of each free-generation segment are
  cut into cycles and classified; ``autonomy_loss`` combines the cycle fit, the transition
  statistics against the PFSM, and the period. 0 for motion that is the PFSM's own.

Beside them, ``free_high_share``: the share of free-generation steps at high w.
"""

from __future__ import annotations

import numpy as np

from torobo_sim.analysis.samples import interaction_mean
from torobo_sim.regime import is_high
from torobo_sim.motion import primitives as P
from torobo_sim.motion import quality

# A free-generation segment shorter than this holds too few cycles to measure; it is left out.
MIN_SEGMENT = 2 * P.PERIOD


def conflict(steps: dict) -> float | None:
    """C = mean over the interaction steps of the excess torque (N*m); None without any."""
    return interaction_mean(steps, "excess_torque")


def free_segments(phase) -> list[tuple[int, int]]:
    """[start, stop) of each maximal run of free-generation steps."""
    free = np.asarray(phase) == "free"
    edges = np.flatnonzero(np.diff(np.concatenate([[0], free.astype(np.int8), [0]])))
    return [(int(a), int(b)) for a, b in zip(edges[::2], edges[1::2])]


def autonomy_loss(fit: float, mean_tv: float, period: float) -> float:
    """L_A = (1 - fit) + TV + |period - P| / P, with P = 20 steps the primitives' period,
    fit the fraction of executed cycles within 0.5 relative error of a primitive, TV the mean
    row total-variation distance between the executed and the PFSM's transition matrix."""
    return (1.0 - fit) + mean_tv + abs(period - P.PERIOD) / P.PERIOD


def autonomy(steps: dict, w_high: float, w_low: float) -> dict:
    """The autonomy measures of one run's free generation: ``loss`` (``autonomy_loss``, None
    where no segment is long enough), ``fit``, ``mean_tv``, ``forbidden_fraction``,
    ``period`` (median over segments), ``n_cycles``, ``n_segments`` and ``free_high_share``.
    The joint angles are the log's ``x_obs`` (normalised, as the robot's sensors read them:
    the true angles unless the run sets a sensor fault); a log without them has no autonomy
    measures."""
    x = np.asarray(steps.get("x_obs", np.zeros((0, 0))), dtype=float)
    has_q = x.ndim == 2 and x.shape[1] == 4
    segs = [(a, b) for a, b in free_segments(steps["phase"]) if b - a >= MIN_SEGMENT] if has_q else []
    free = np.asarray(steps["phase"]) == "free"
    high = is_high(steps["w"], w_high, w_low)
    share = float(high[free].mean()) if free.any() else None
    if not segs:
        return {"loss": None, "fit": None, "mean_tv": None, "forbidden_fraction": None, "period": None,
                "n_cycles": 0, "n_segments": 0, "free_high_share": share}
    counts, rel_all, periods = np.zeros((len(P.NAMES),) * 2), [], []
    for a, b in segs:
        labels, _lengths, rel = quality.classify_cycles(x[a:b])
        rel_all.extend(rel)
        counts += P.count_transitions(np.array(labels))
        periods.append(quality.autocorrelation_period(x[a:b]))
    tr = quality.transition_stats_from_counts(counts)
    fit, period = quality.fit_fraction(rel_all), float(np.median(periods))
    return {"loss": autonomy_loss(fit, tr["mean_tv"], period), "fit": fit, "mean_tv": tr["mean_tv"],
            "forbidden_fraction": tr["forbidden_fraction"], "period": period, "n_cycles": len(rel_all),
            "n_segments": len(segs), "free_high_share": share}


def mean_of(values) -> float | None:
    """The mean of the finite values among ``values`` (None where there is none): the one
    average of per-run objectives, over episodes (``learn-policy``) or seeds (``fronts``)."""
    v = [float(x) for x in values if x is not None and np.isfinite(x)]
    return float(np.mean(v)) if v else None


def objective(conflict_value: float, autonomy_loss_value: float, lam: float) -> float:
    """J = C + lambda * L_A: the conflict plus lambda times the autonomy loss (lambda in N*m
    per unit of loss); what ``learn-policy`` minimises."""
    return conflict_value + lam * autonomy_loss_value
