"""Regulation policies on the conflict-autonomy plane (docs/learned_policy.md): per task with
free generation, each policy's conflict and autonomy loss (``analysis.objectives``), seeds
averaged within each model, then mean and 95 % CI across models; the non-dominated set; and
each learned policy against the study's rule, paired by model."""

from __future__ import annotations

from torobo_sim.analysis import objectives
from torobo_sim.analysis.stats import ci_excludes_zero, mean_ci, paired_difference

STUDY_RULE = "adaptive"
QUANTITIES = ("conflict", "autonomy_loss", "free_high_share")


def run_objectives(run) -> dict:
    """conflict, autonomy_loss and free_high_share of one run (``analysis.inputs.Run``)."""
    a = objectives.autonomy(run.log.steps, run.w_high, run.w_low)
    return {"conflict": objectives.conflict(run.log.steps), "autonomy_loss": a["loss"],
            "free_high_share": a["free_high_share"]}


def dominates(a: dict, b: dict) -> bool:
    """a dominates b: no worse on conflict and autonomy loss (means), better on one."""
    ca, la, cb, lb = a["conflict"]["mean"], a["autonomy_loss"]["mean"], b["conflict"]["mean"], b["autonomy_loss"]["mean"]
    if None in (ca, la, cb, lb):
        return False
    return ca <= cb and la <= lb and (ca < cb or la < lb)


def beats_both(vs: dict) -> str:
    """The verdict of a policy against the study's rule from the paired differences
    (policy - rule) across models: "yes" where both CIs lie below zero."""
    c, la = vs["conflict"], vs["autonomy_loss"]
    if c["mean"] is None or la["mean"] is None:
        return "undefined"
    below = [ci_excludes_zero(d) and d["ci_high"] < 0 for d in (c, la)]
    if all(below):
        return "yes"
    if c["mean"] < 0 and la["mean"] < 0:
        return "lower means on both, not both CIs below zero"
    return "no"


def fronts(runs) -> dict:
    """task -> {"policies": {policy: {quantity: mean_ci, "models": [...], "per_model": {...}}},
    "pareto": [...], "versus_rule": {policy: {...}}} for the structured tasks present with
    two or more policies."""
    out = {}
    for task in sorted({r.task for r in runs if r.structured}):
        task_runs = [r for r in runs if r.task == task]
        per = {}
        for r in task_runs:
            per.setdefault(r.policy, {}).setdefault(r.model, []).append(run_objectives(r))
        if len(per) < 2:
            continue
        table = {}
        for policy, models in sorted(per.items()):
            per_model = {m: {q: objectives.mean_of(o[q] for o in objs) for q in QUANTITIES} for m, objs in sorted(models.items())}
            table[policy] = {q: mean_ci([v[q] for v in per_model.values() if v[q] is not None]) for q in QUANTITIES}
            table[policy]["models"] = sorted(per_model)
            table[policy]["per_model"] = per_model
        pareto = [p for p in table if not any(dominates(table[o], table[p]) for o in table if o != p)]
        versus = {}
        if STUDY_RULE in table:
            ref = table[STUDY_RULE]["per_model"]
            for policy, row in table.items():
                if policy == STUDY_RULE:
                    continue
                models = [m for m in row["per_model"] if m in ref]
                versus[policy] = {q: paired_difference([row["per_model"][m][q] if row["per_model"][m][q] is not None
                                                        else float("nan") for m in models],
                                                       [ref[m][q] if ref[m][q] is not None else float("nan")
                                                        for m in models])
                                  for q in ("conflict", "autonomy_loss")}
                versus[policy]["models"] = models
                versus[policy]["beats_both"] = beats_both(versus[policy])
        out[task] = {"policies": table, "pareto": pareto, "versus_rule": versus}
    return out
