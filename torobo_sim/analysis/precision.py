"""The sensory-precision estimate as the logs hold it (``/torobo/precision``; docs/method.md,
section 8, "Sensory precision"), for the runs that logged it.

Per run, over its free-generation steps (no human touching the robot: an innovation there comes
from the sensors or the model, never from a push), with v_i(t) the unexplained innovation the
estimate tracks for joint i and pi_i(t) its precision:

    pi_i   mean of pi_i(t) over the free steps                          (per observed joint)
    pi'_i  mean of pi_i(t) over the interaction steps                   (per observed joint; none without)
    S      median over the free steps of  sum_i v_i(t) / Thr_L           (the innovation, all joints)
    S_pi   median over the free steps of  sum_i pi_i(t) v_i(t) / Thr_L   (what the weights keep of it)

Thr_L the run's ``[regulation] thr_low``, below which the error the regulator reads must fall
for it to return to high w. The estimate judges each joint's v_i against sigma^2; S and S_pi
put the innovation of all joints together on the regulator's scale (a comparison of scales:
v is the innovation's, not the reconstruction error the regulator reads). A model's runs
under several seeds are averaged first (``model_summary``). A run without the channel, or
without free-generation steps, has no summary. Reads logs only.
"""

from __future__ import annotations

import numpy as np

from torobo_sim.analysis.stats import mean_of_present
from torobo_sim.logs.reader import read_precision

FREE, INTERACTION = "free", "interaction"
FIGURES = ("innovation_over_thr_low", "weighted_innovation_over_thr_low")


def run_summary(run) -> dict | None:
    """``run`` (``inputs.Run``): {"joints", "pi_free" (per joint), "pi_interaction" (pi', per
    joint, None without interaction steps), "innovation_over_thr_low" (S),
    "weighted_innovation_over_thr_low" (S_pi), "n_free"} (module docstring), or None."""
    est = read_precision(run.path)
    if est is None:
        return None
    steps = run.log.steps
    step, phase = np.asarray(steps["step"], np.int64), np.asarray(steps["phase"])

    def rows_of(name):  # the estimate's rows at the steps of this phase
        return np.flatnonzero(np.isin(est["step"], step[phase == name]))

    rows, inter = rows_of(FREE), rows_of(INTERACTION)
    if rows.size == 0:
        return None
    pi, v = est["precision"][rows], est["unexplained"][rows]
    thr_low = float(run.meta.regulation["thr_low"])
    return {"joints": list(run.meta["observed_joints"]), "pi_free": pi.mean(axis=0).tolist(),
            "pi_interaction": est["precision"][inter].mean(axis=0).tolist() if inter.size else None,
            "innovation_over_thr_low": float(np.median(v.sum(axis=1)) / thr_low),
            "weighted_innovation_over_thr_low": float(np.median((pi * v).sum(axis=1)) / thr_low),
            "n_free": int(rows.size)}


def model_summary(summaries: list[dict]) -> dict:
    """One model's summary from its runs' (``run_summary``): each figure averaged over the runs
    (``pi_interaction`` over those that have it), the step counts summed."""
    return {"joints": summaries[0]["joints"], "n_runs": len(summaries),
            "pi_free": np.mean([s["pi_free"] for s in summaries], axis=0).tolist(),
            "pi_interaction": mean_of_present([s["pi_interaction"] for s in summaries]),
            **{k: float(np.mean([s[k] for s in summaries])) for k in FIGURES},
            "n_free": sum(s["n_free"] for s in summaries)}


def precision_summaries(runs) -> dict:
    """task -> policy -> model -> ``model_summary`` of the runs whose log has the estimate and
    free-generation steps (an empty dict when none has)."""
    by = {}
    for r in runs:
        s = run_summary(r)
        if s is not None:
            by.setdefault(r.task, {}).setdefault(r.policy, {}).setdefault(r.model, []).append(s)
    return {t: {p: {m: model_summary(v) for m, v in sorted(by_m.items())} for p, by_m in sorted(by_p.items())}
            for t, by_p in sorted(by.items())}


def table_header(joints) -> list[str]:
    """The column names of a table of these summaries: pi per joint (free generation /
    interaction), then S and S_pi."""
    return [f"pi, {j} (free / interaction)" for j in joints] + ["sum v / Thr_L", "sum pi v / Thr_L"]


def table_cells(pi_free, pi_interaction, s: float, s_pi: float) -> list[str]:
    """A row's cells under ``table_header`` (``pi_interaction`` None: n/a)."""
    inter = pi_interaction if pi_interaction is not None else [None] * len(pi_free)
    return [f"{p:.2f} / " + ("n/a" if q is None else f"{q:.2f}") for p, q in zip(pi_free, inter)] + \
        [f"{s:.2f}", f"{s_pi:.2f}"]
