"""Do two sets of runs agree? The rule of docs/fast_path.md ("float32"), for any two sets of
logs of the same runs made two ways (two precisions, two code versions, two machines).

Runs are paired by (task, model, policy, seed). Per metric (``METRICS``: the regime statistics
and per-regime means of ``regression.regression_metrics``, and the high-w share of the summary
samples), each model's value is the mean over its seeds (the models are the replicates, as in
every statistic of the study), d = B - A per model, and the two sets agree on the metric when

    the Student-t 95 % CI of mean d contains 0   and   |mean d| <= tol,
    tol = max(REL_TOL * |mean A|, half-width of the 95 % CI of mean A across models).

``EFFECT`` (the study's excess-torque difference, high - low w) must also keep its CI above 0
in B wherever it has it in A.
"""

from __future__ import annotations

import numpy as np

from torobo_sim.analysis import stats
from torobo_sim.analysis.regression import regression_metrics
from torobo_sim.errors import UserError

METRICS = ("excess_torque_high", "excess_torque_low", "excess_torque_diff", "excess_torque_interaction",
           "human_force_interaction", "switches", "recon_error_high", "recon_error_low", "high_share")
EFFECT = "excess_torque_diff"
REL_TOL = 0.10


def run_metrics(run) -> dict:
    """``regression_metrics`` of one run and the share of its summary samples under high w."""
    m = regression_metrics(run)
    n = m["n_high"] + m["n_low"]
    m["high_share"] = m["n_high"] / n if n else None
    return m


class Unpaired(UserError):
    """Runs of one set without a partner in the other."""


def pair_runs(runs_a: list, runs_b: list, paired_only: bool = False) -> tuple[list[tuple], int]:
    """([(run in A, run in B)] paired by ``Run.key`` (task, model, policy, seed), in A's order;
    the number of runs left without a partner). Unpaired runs are a one-line ``Unpaired`` unless
    ``paired_only`` (then they are left out and counted)."""
    a, b = {r.key: r for r in runs_a}, {r.key: r for r in runs_b}
    missing = [k for k in a if k not in b] + [k for k in b if k not in a]
    if missing and not paired_only:
        k = missing[0]
        raise Unpaired(f"{len(missing)} run(s) without a partner in the other set, e.g. task {k[0]}, model {k[1]}, "
                        f"policy {k[2]}, seed {k[3]}")
    pairs = [(a[k], b[k]) for k in a if k in b]
    if not pairs:
        raise UserError("no run of one set has a partner (same task, model, policy and seed) in the other")
    return pairs, len(missing)


def _model_means(values: list[tuple]) -> dict:
    """[(model, value)] -> {model: mean over its seeds} (None values dropped)."""
    per: dict = {}
    for model, v in values:
        if v is not None:
            per.setdefault(model, []).append(float(v))
    return {m: float(np.mean(v)) for m, v in per.items()}


def metric_agreement(a: dict, b: dict) -> dict:
    """The rule on one metric from per-model means ``a`` and ``b`` ({model: value})."""
    models = sorted(set(a) & set(b))
    va, vb = [a[m] for m in models], [b[m] for m in models]
    ref = stats.mean_ci(va)
    d = stats.paired_difference(vb, va)
    out = {"models": models, "a": ref, "b": stats.mean_ci(vb), "difference": d}
    if d["ci_low"] is None or ref["mean"] is None:
        return dict(out, tol=None, agrees=None, why="fewer than 2 models with a value in both sets")
    half = (ref["ci_high"] - ref["ci_low"]) / 2.0
    tol = max(REL_TOL * abs(ref["mean"]), half)
    shift = not bool(d["ci_low"] <= 0.0 <= d["ci_high"])
    big = bool(abs(d["mean"]) > tol)
    why = "; ".join(w for w, bad in (("CI of the difference excludes 0", shift),
                                     (f"|mean difference| {abs(d['mean']):.4g} > tol {tol:.4g}", big)) if bad)
    return dict(out, tol=float(tol), agrees=not (shift or big), why=why)


def agreement(runs_a: list, runs_b: list, paired_only: bool = False) -> dict:
    """The rule on every metric of the paired runs (``pair_runs``); ``agrees`` is True when
    every metric agrees and the effect holds in B wherever it holds in A, and None when the
    rule cannot decide (a metric without a CI: fewer than 2 models; ``undecided`` names them)."""
    pairs, unpaired = pair_runs(runs_a, runs_b, paired_only)
    ma = [(ra.model, run_metrics(ra)) for ra, _ in pairs]
    mb = [(rb.model, run_metrics(rb)) for _, rb in pairs]
    metrics = {k: metric_agreement(_model_means([(m, v[k]) for m, v in ma]), _model_means([(m, v[k]) for m, v in mb]))
               for k in METRICS}
    eff = metrics[EFFECT]
    effect_in_a = bool(eff["a"]["ci_low"] is not None and eff["a"]["ci_low"] > 0)
    effect_in_b = bool(eff["b"]["ci_low"] is not None and eff["b"]["ci_low"] > 0)
    effect_holds = effect_in_b or not effect_in_a
    undecided = [k for k, v in metrics.items() if v["agrees"] is None]
    every = all(v["agrees"] for v in metrics.values())
    return {"pairs": len(pairs), "undecided": undecided, "unpaired": unpaired, "models": sorted({ra.model for ra, _ in pairs}),
            "metrics": metrics, "effect": EFFECT, "effect_in_a": effect_in_a, "effect_in_b": effect_in_b,
            "effect_holds": effect_holds, "rel_tol": REL_TOL,
            "agrees": None if undecided else bool(every and effect_holds)}


def table_lines(res: dict) -> list[str]:
    """The result as a markdown table, one row per metric."""
    def f(v):
        return "-" if v is None else f"{v:.4g}"

    lines = ["| metric | A: mean [95 % CI] | B: mean [95 % CI] | B - A [95 % CI] | tol | agrees |",
             "|---|---|---|---|---|---|"]
    for k, v in res["metrics"].items():
        a, b, d = v["a"], v["b"], v["difference"]
        lines.append(f"| {k} | {f(a['mean'])} [{f(a['ci_low'])}, {f(a['ci_high'])}] | {f(b['mean'])} "
                     f"[{f(b['ci_low'])}, {f(b['ci_high'])}] | {f(d['mean'])} [{f(d['ci_low'])}, {f(d['ci_high'])}] | "
                     f"{f(v['tol'])} | {'yes' if v['agrees'] else 'no: ' + v['why']} |")
    return lines
