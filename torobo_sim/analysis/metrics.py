"""Per-run and across-model statistics (docs/method.md, section 7), as plain JSON-ready dicts.

Order of aggregation: within one run (one task, model, policy, seed), each metric is
averaged over the summary samples of each regime; a model's runs under several human seeds
are averaged next (seeds are not extra models); across the models, those per-model means are
the replicates (n = number of models) of a Student-t mean and CI; the regime effect is the
paired high-minus-low difference per model, and the policy effect the paired
adaptive-minus-fixed difference per model.
"""

from __future__ import annotations

import numpy as np

from torobo_sim.analysis import samples, stats
from torobo_sim.analysis.inputs import Run, finite_or_none
from torobo_sim.policies import STUDY_POLICIES as POLICIES  # the full design; graded is extra

METRICS = ("recon_error", "recon_error_avg", "kl_l1", "kl_l2", "pred_error", "excess_torque")
LABELS = {
    "recon_error": "reconstruction error ||X_t − X̄_t||² (norm. units²)",
    "recon_error_avg": "window-mean reconstruction error E_r (norm. units²)",
    "kl_l1": "raw KL, layer 1 (bottom) (nats)",
    "kl_l2": "raw KL, layer 2 (top) (nats)",
    "pred_error": "prospective prediction error (norm. units)",
    "excess_torque": "excess torque (N·m)",
}
# The study's signature: sign of (high-w minus low-w) when low w does what it should
# (lower reconstruction error, higher KL, lower prediction error, lower excess torque).
EXPECTED_SIGN = {"recon_error": +1, "recon_error_avg": +1, "kl_l1": -1, "kl_l2": -1,
                 "pred_error": +1, "excess_torque": +1}
ADAPTIVE = "adaptive"


def run_summary(run: Run) -> dict:
    """Per-regime means of METRICS over the run's summary samples, the sample counts per
    regime and metric (NaNs, e.g. a missing last pred_error, are not samples), and the
    number of meta-prior transitions in the whole run and within the summary period."""
    s = run.log.steps
    high, keep = samples.run_samples(run)
    switches = samples.transition_steps(high)
    out = {"file": str(run.path), "steps": int(len(s["w"])), "n_transitions": int(len(switches)),
           "n_transitions_interaction": int(np.sum(np.asarray(s["phase"])[switches] == "interaction")),
           "n_summary_samples": int(keep.sum())}
    means = {m: samples.regime_means(s[m], high, keep) for m in METRICS}
    for regime, mask in (("high", keep & high), ("low", keep & ~high)):
        r = {"n_samples": int(mask.sum())}
        for m in METRICS:
            r[m], r[f"n_{m}"] = finite_or_none(means[m][regime][0]), means[m][regime][1]
        out[regime] = r
    pooled = {}
    for m in METRICS:
        v = np.asarray(s[m], dtype=float)[keep]
        v = v[np.isfinite(v)]
        pooled[m] = finite_or_none(v.mean()) if v.size else None
    pooled["n_samples"] = int(keep.sum())
    out["all"] = pooled
    out["low_w_fraction"] = low_w_fraction_by_phase(s["phase"], high)
    out["low_w_free_origin"] = samples.free_low_w_origin(s["phase"], high)
    out["dwell"] = samples.dwell_statistics(high)
    out["human_share_interaction"] = samples.interaction_mean(s, "human_share")
    return out


def model_summary(runs: list[dict]) -> dict:
    """One model's summary from its runs under several seeds: each per-regime (and pooled)
    mean averaged over the runs that have it; counts summed."""
    avg = stats.mean_of_present
    out = {"files": [r["file"] for r in runs], "n_runs": len(runs),
           "steps": sum(r["steps"] for r in runs),
           "n_transitions": sum(r["n_transitions"] for r in runs),
           "n_transitions_interaction": sum(r["n_transitions_interaction"] for r in runs),
           "n_summary_samples": sum(r["n_summary_samples"] for r in runs)}
    for part in ("high", "low", "all"):
        out[part] = {m: avg([r[part][m] for r in runs]) for m in METRICS}
        out[part]["n_samples"] = sum(r[part]["n_samples"] for r in runs)
        if part != "all":
            out[part].update({f"n_{m}": sum(r[part][f"n_{m}"] for r in runs) for m in METRICS})
    out["low_w_fraction"] = {p: avg([r["low_w_fraction"][p] for r in runs]) for p in ("free", "interaction")}
    # each of ``samples.free_low_w_origin``'s figures averaged over the runs (None-valued ones left out)
    origins = [r["low_w_free_origin"] for r in runs if r.get("low_w_free_origin") is not None]
    out["low_w_free_origin"] = {k: avg([o[k] for o in origins]) for k in origins[0]} if origins else None
    out["human_share_interaction"] = avg([r["human_share_interaction"] for r in runs])
    return out


def low_w_fraction_by_phase(phase, high) -> dict:
    """Share of steps under low w in each phase ('free', 'interaction'; None where a run has
    no such steps): low w during free generation, with no human touching the robot, is a
    switch the world did not call for (e.g. driven by a faulty sensor)."""
    phase = np.asarray(phase)
    return {p: (float(np.mean(~high[phase == p])) if np.any(phase == p) else None)
            for p in ("free", "interaction")}


def _value(summary: dict | None, part: str, metric: str) -> float:
    if summary is None or summary[part][metric] is None:
        return float("nan")
    return float(summary[part][metric])


def regime_effects(per_model: dict) -> dict:
    """For one task and policy: per metric, the across-model mean/CI of each regime and the
    paired high-minus-low difference. ``per_model`` maps model -> run_summary."""
    models = sorted(per_model)
    out = {"models": models}
    for m in METRICS:
        hi = [_value(per_model[k], "high", m) for k in models]
        lo = [_value(per_model[k], "low", m) for k in models]
        out[m] = {"high": {**stats.mean_ci(hi), "per_model": [finite_or_none(x) for x in hi]},
                  "low": {**stats.mean_ci(lo), "per_model": [finite_or_none(x) for x in lo]},
                  "diff_high_minus_low": stats.paired_difference(hi, lo)}
    out["n_samples"] = {r: [per_model[k][r]["n_samples"] for k in models] for r in samples.REGIMES}
    out["n_transitions"] = [per_model[k]["n_transitions"] for k in models]
    return out


def policy_effects(by_policy: dict) -> dict:
    """For one task: adaptive against each other policy present (the fixed ones first), on
    the pooled summary samples of each run. Per metric: across-model mean/CI of both policies and the paired
    adaptive-minus-fixed difference (models present under both policies)."""
    out = {}
    if ADAPTIVE not in by_policy:
        return out
    others = [p for p in POLICIES if p != ADAPTIVE and p in by_policy] + sorted(set(by_policy) - set(POLICIES))
    for other in others:
        models = sorted(set(by_policy[ADAPTIVE]) & set(by_policy[other]))
        if not models:
            continue
        comp = {"models": models}
        for m in METRICS:
            a = [_value(by_policy[ADAPTIVE][k], "all", m) for k in models]
            b = [_value(by_policy[other][k], "all", m) for k in models]
            comp[m] = {ADAPTIVE: {**stats.mean_ci(a), "per_model": [finite_or_none(x) for x in a]},
                       other: {**stats.mean_ci(b), "per_model": [finite_or_none(x) for x in b]},
                       "diff_adaptive_minus_other": stats.paired_difference(a, b)}
        out[f"adaptive_vs_{other}"] = comp
    return out


def effect_verdict(metric: str, diff: dict) -> str:
    """'holds' (CI excludes zero in the expected direction), 'reversed' (excludes zero, the
    other way), 'not shown' (CI includes zero) or 'undefined' (fewer than two models)."""
    if diff.get("ci_low") is None:
        return "undefined"
    if not stats.ci_excludes_zero(diff):
        return "not shown"
    return "holds" if np.sign(diff["mean"]) == EXPECTED_SIGN[metric] else "reversed"


def analyse(runs: list[Run]) -> dict:
    """All statistics of a set of runs: per run, per task x policy regime effects, and per
    task the policy comparison."""
    per_run, listed = {}, []
    for r in sorted(runs, key=lambda r: (r.task, r.policy, r.model, str(r.seed))):
        summary = run_summary(r)
        per_run.setdefault(r.task, {}).setdefault(r.policy, {}).setdefault(r.model, []).append(summary)
        listed.append({"task": r.task, "policy": r.policy, "model": r.model, "seed": r.seed, "file": str(r.path),
                       "dwell": summary["dwell"], "human_share_interaction": summary["human_share_interaction"]})
    tree = {t: {p: {m: model_summary(v) for m, v in by_m.items()} for p, by_m in by_p.items()}
            for t, by_p in per_run.items()}
    effects, policies, verdicts = {}, {}, {}
    for task in sorted(tree):
        effects[task] = {p: regime_effects(tree[task][p]) for p in sorted(tree[task])}
        policies[task] = policy_effects(tree[task])
        if ADAPTIVE in effects[task]:
            verdicts[task] = {m: effect_verdict(m, effects[task][ADAPTIVE][m]["diff_high_minus_low"]) for m in METRICS}
    return {"runs": tree, "per_run": listed, "regime_effects": effects, "policy_comparison": policies,
            "signature": verdicts}


# The columns of ``run_row`` (a sweep index's summary columns), in order.
RUN_ROW_COLUMNS = tuple(f"{m}_{r}" for m in METRICS for r in samples.REGIMES) + (
    "switches", "median_dwell_high", "median_dwell_low", "n_samples_high", "n_samples_low",
    "low_w_fraction_interaction", "human_share_interaction")


def run_row(run: Run) -> dict:
    """One run's summary as flat numbers (a sweep index row, ``RUN_ROW_COLUMNS``): per-regime
    means of METRICS (``<metric>_high``, ``<metric>_low``), the number of meta-prior
    transitions (``switches``), the median dwell of each regime, the summary sample counts,
    the low-w share of interaction and the human's interaction share (``run_summary``'s
    values; None where undefined)."""
    s = run_summary(run)
    row = {f"{m}_{regime}": s[regime][m] for m in METRICS for regime in samples.REGIMES}
    row.update(switches=s["n_transitions"], median_dwell_high=s["dwell"]["median_dwell_high"],
               median_dwell_low=s["dwell"]["median_dwell_low"], n_samples_high=s["high"]["n_samples"],
               n_samples_low=s["low"]["n_samples"], low_w_fraction_interaction=s["low_w_fraction"]["interaction"],
               human_share_interaction=finite_or_none(s["human_share_interaction"]))
    return {c: row[c] for c in RUN_ROW_COLUMNS}
