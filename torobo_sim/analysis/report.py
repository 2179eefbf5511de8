"""report.md: the study's tables (means, 95% CIs, paired differences) per task and metric,
the policy comparison, and a plain statement of which regime effects hold."""

from __future__ import annotations

import numpy as np

from torobo_sim.analysis import samples
from torobo_sim.analysis.metrics import ADAPTIVE, EXPECTED_SIGN, LABELS, METRICS, effect_verdict
from torobo_sim.analysis.stats import ci_excludes_zero

SIGNATURE = {  # what low w should do, per metric (the study's signature)
    "recon_error": "lower reconstruction error (instantaneous)",
    "recon_error_avg": "lower window-mean reconstruction error E_r",
    "kl_l1": "higher KL in layer 1",
    "kl_l2": "higher KL in layer 2",
    "pred_error": "lower prospective prediction error",
    "excess_torque": "lower excess torque",
}


FIGURE_KINDS = ("timeseries", "regimes", "policies", "dwell", "split", "triggered", "vs_fixed", "front")


def fmt(x, digits: int = 4) -> str:
    return "n/a" if x is None else f"{x:.{digits}g}"


def fmt_ci(d: dict, digits: int = 4) -> str:
    """Mean [CI low, CI high], or the mean alone where n is too small for a CI."""
    if d.get("mean") is None:
        return "n/a"
    if d.get("ci_low") is None:
        return f"{fmt(d['mean'], digits)} (no CI, n = {d['n']})"
    return f"{fmt(d['mean'], digits)} [{fmt(d['ci_low'], digits)}, {fmt(d['ci_high'], digits)}]"


def regime_table(effects: dict) -> list[str]:
    lines = ["| metric | high-w mean [95% CI] | low-w mean [95% CI] | high − low [95% CI] | expected sign | verdict |",
             "|---|---|---|---|---|---|"]
    for m in METRICS:
        e = effects[m]
        d = e["diff_high_minus_low"]
        lines.append(f"| {m} | {fmt_ci(e['high'])} | {fmt_ci(e['low'])} | {fmt_ci(d)} | "
                     f"{'+' if EXPECTED_SIGN[m] > 0 else '−'} | {effect_verdict(m, d)} |")
    return lines


def samples_table(effects: dict) -> list[str]:
    lines = ["| model | high-w samples | low-w samples | transitions |", "|---|---|---|---|"]
    for i, model in enumerate(effects["models"]):
        lines.append(f"| {model} | {effects['n_samples']['high'][i]} | {effects['n_samples']['low'][i]} | "
                     f"{effects['n_transitions'][i]} |")
    return lines


def regime_statement(task: str, effects: dict) -> str:
    """One plain paragraph: which regime effects hold, which are reversed, which not shown."""
    groups = {"holds": [], "reversed": [], "not shown": [], "undefined": []}
    for m in METRICS:
        groups[effect_verdict(m, effects[m]["diff_high_minus_low"])].append(m)
    parts = [f"**{task}** (adaptive policy, n = {len(effects['models'])} models):"]
    if groups["holds"]:
        parts.append("the CI of the high − low difference excludes zero in the expected direction for "
                     + ", ".join(f"{m} (low w gives {SIGNATURE[m]})" for m in groups["holds"]) + ";")
    else:
        parts.append("no regime effect holds with a CI that excludes zero in the expected direction;")
    if groups["reversed"]:
        parts.append("the CI excludes zero but in the opposite direction for " + ", ".join(groups["reversed"]) + ";")
    if groups["not shown"]:
        parts.append("the CI includes zero (effect not shown) for " + ", ".join(groups["not shown"]) + ";")
    if groups["undefined"]:
        parts.append("no CI could be formed (a regime missing, or fewer than two models) for " + ", ".join(groups["undefined"]) + ";")
    return " ".join(parts).rstrip(";") + "."


def policy_table(comparison: dict) -> list[str]:
    others = [k.removeprefix("adaptive_vs_") for k in comparison]
    head = "| metric | adaptive | " + " | ".join(others) + " | " + " | ".join(f"adaptive − {o} [95% CI]" for o in others) + " |"
    lines = [head, "|" + "---|" * (2 + 2 * len(others))]
    for m in METRICS:
        first = comparison[f"adaptive_vs_{others[0]}"][m][ADAPTIVE]
        cells = [fmt_ci(first)] + [fmt_ci(comparison[f"adaptive_vs_{o}"][m][o]) for o in others]
        diffs = []
        for o in others:
            d = comparison[f"adaptive_vs_{o}"][m]["diff_adaptive_minus_other"]
            diffs.append(fmt_ci(d) + (" *" if ci_excludes_zero(d) else ""))
        lines.append(f"| {m} | " + " | ".join(cells) + " | " + " | ".join(diffs) + " |")
    lines.append("")
    lines.append("`*`: the 95% CI of the paired difference excludes zero.")
    return lines


def policy_statement(task: str, comparison: dict) -> str:
    parts = []
    for key, comp in comparison.items():
        other = key.removeprefix("adaptive_vs_")
        lower = [m for m in METRICS if ci_excludes_zero(comp[m]["diff_adaptive_minus_other"]) and comp[m]["diff_adaptive_minus_other"]["mean"] < 0]
        higher = [m for m in METRICS if ci_excludes_zero(comp[m]["diff_adaptive_minus_other"]) and comp[m]["diff_adaptive_minus_other"]["mean"] > 0]
        none = [m for m in METRICS if m not in lower + higher]
        s = f"against {other} (n = {len(comp['models'])}): adaptive is lower in {', '.join(lower) or 'none'}, higher in {', '.join(higher) or 'none'}"
        s += f"; no difference shown (CI includes zero) in {', '.join(none) or 'none'}"
        parts.append(s)
    return f"**{task}** policies — " + "; ".join(parts) + "."


def rules_text() -> list[str]:
    return [
        "- Regime of a step: high-w where the active meta-prior w >= sqrt(w_H·w_L) (for two-valued policies: w = w_H), else low-w.",
        "- Summary samples, any task whose schedule has free segments (the study's Tasks 1 and 2; the log's `structured`): "
        "interaction steps only (phase = 'interaction'), "
        f"without the first {samples.SETTLE_STEPS} steps under each new meta-prior (steps t0 .. t0+{samples.SETTLE_STEPS - 1} "
        "after a regime transition at t0). Any task without free segments (Task 3): every step. NaN values (a field a log could not fill) are not samples.",
        "- Within a run, each metric is averaged over its summary samples per regime; a model's runs under several human seeds are then averaged (one value per model and regime; neither time steps nor seeds are replicates).",
        "- Across models: mean and 95% Student-t CI, mean ± t(0.975, n−1)·s/√n; regime effect: the paired high − low difference per model, its mean and CI.",
        "- Policies: each run's metric averaged over all its summary samples (both regimes); paired adaptive − other-policy difference per model.",
    ]


def dwell_table(per_run: list[dict], policy: str = ADAPTIVE) -> list[str]:
    """Every run of ``policy``: switches, median dwell per regime, bounce-back fraction, and
    whether it meets the criteria (median dwell >= 10 in each regime, bounce-backs <= 10%)."""
    lines = ["| task | model | seed | transitions | median dwell high | median dwell low | bounce-backs / H→L | "
             "human share (interaction) | meets |", "|---|---|---|---|---|---|---|---|---|"]
    for r in per_run:
        if r["policy"] != policy:
            continue
        d = r["dwell"]
        bf = d["bounce_fraction"]
        meets = (d["median_dwell_high"] is not None and d["median_dwell_low"] is not None
                 and d["median_dwell_high"] >= samples.DWELL_MIN and d["median_dwell_low"] >= samples.DWELL_MIN
                 and (bf is None or bf <= samples.BOUNCE_MAX))
        lines.append(f"| {r['task']} | {r['model']} | {r['seed']} | {d['n_transitions']} | {fmt(d['median_dwell_high'])} | "
                     f"{fmt(d['median_dwell_low'])} | {d['n_bounce_backs']}/{d['n_high_to_low']}"
                     f"{'' if bf is None else f' ({100 * bf:.1f}%)'} | {fmt(r['human_share_interaction'], 3)} | "
                     f"{'yes' if meets else '**no**'} |")
    return lines


def confound_lines(task: str, c: dict) -> list[str]:
    """The confound analyses of one task as short tables."""
    L = [f"Dwell times (all adaptive runs pooled): median high-w {fmt(_median(c['dwell']['high']))} steps, "
         f"median low-w {fmt(_median(c['dwell']['low']))} steps; bounce-backs {c['dwell']['n_bounce_backs']} of "
         f"{c['dwell']['n_high_to_low']} H→L switches.", ""]
    for key, title in (("by_primitive", "imposed primitive"), ("by_onset", "steps since interaction onset")):
        L += [f"Excess-torque regime contrast by {title} (summary samples, across models):", "",
              "| cell | high-w [95% CI] | low-w [95% CI] | high − low [95% CI] | low-w share of steps |", "|---|---|---|---|---|"]
        for cell, e in c[key]["cells"].items():
            L.append(f"| {cell} | {fmt_ci(e['high'], 3)} | {fmt_ci(e['low'], 3)} | {fmt_ci(e['diff_high_minus_low'], 3)} | "
                     f"{fmt_ci(e['low_share'], 2)} |")
        L.append("")
    comp = c.get("adaptive_high_vs_fixed_high")
    if comp:
        L += ["Adaptive high-w steps against fixed-high at the same time since onset (excess torque):", "",
              "| steps since onset | adaptive high-w | fixed-high | adaptive − fixed [95% CI] |", "|---|---|---|---|"]
        for b, e in comp["bins"].items():
            L.append(f"| {b} | {fmt_ci(e['adaptive_high'], 3)} | {fmt_ci(e['fixed_high'], 3)} | "
                     f"{fmt_ci(e['diff_adaptive_minus_fixed'], 3)} |")
        L.append("")
    return L


def _median(v):
    return float(np.median(v)) if len(v) else None


def render(result: dict, title: str = "Analysis report") -> str:
    """The whole report.md from the analysis result (metrics.json content + figure paths)."""
    L = [f"# {title}", "", f"{len(result['inputs'])} run logs; generated by `{result['generated_by']}` "
         f"(torobo_sim {result['version']}). Every number below is in metrics.json, which lists each input file with its sha256.", ""]
    L += ["## Rules", ""] + rules_text() + [""]
    L += ["## Metrics", ""] + [f"- `{m}`: {LABELS[m]}" for m in METRICS] + [""]
    figs = result["figures"]
    for task in sorted(result["regime_effects"]):
        L += [f"## {task}", ""]
        effects = result["regime_effects"][task]
        if ADAPTIVE in effects:
            e = effects[ADAPTIVE]
            L += [f"### Regime effects (adaptive policy, n = {len(e['models'])} models: {', '.join(e['models'])})", ""]
            L += regime_table(e) + [""]
            L += [regime_statement(task, e), ""]
            L += ["Samples per model (after exclusions) and meta-prior transitions per run:", ""] + samples_table(e) + [""]
        else:
            L += ["No adaptive runs: no regime comparison.", ""]
        for pol in sorted(p for p in effects if p != ADAPTIVE):
            e = effects[pol]
            L += [f"### Policy {pol}: per-regime means (n = {len(e['models'])} models)", "",
                  "| metric | high-w mean [95% CI] | low-w mean [95% CI] |", "|---|---|---|"]
            L += [f"| {m} | {fmt_ci(e[m]['high'])} | {fmt_ci(e[m]['low'])} |" for m in METRICS] + [""]
        comp = result["policy_comparison"].get(task)
        if comp:
            L += ["### Adaptive against the other policies", ""] + policy_table(comp) + ["", policy_statement(task, comp), ""]
        if task in result.get("confounds", {}):
            L += ["### What the pooled contrast hides", ""] + confound_lines(task, result["confounds"][task])
        if task in result.get("fronts", {}):
            L += ["### Conflict and autonomy of the policies (docs/learned_policy.md)", ""]
            L += front_lines(task, result["fronts"][task]) + [""]
        L += ["### Figures", ""]
        L += [f"![{task} {kind}]({figs[task][kind]})" for kind in FIGURE_KINDS if kind in figs.get(task, {})]
        L += [""]
    if any(r["policy"] == ADAPTIVE for r in result.get("per_run", [])):
        L += ["## Dwell statistics of every adaptive run", ""] + dwell_table(result["per_run"]) + [""]
    if result.get("precision"):
        L += ["## Sensory precision during free generation", ""] + precision_table(result["precision"]) + [""]
    if result.get("kpca"):
        L += ["## Kernel PCA (RBF)", ""]
        for name, k in result["kpca"].items():
            L += [f"### {name} (model {k['model']}, {k['policy']} runs)", ""]
            for kind in ("states", "outputs"):
                d = k.get(kind)
                if d is None or "skipped" in d:
                    L.append(f"- {kind}: " + ("not logged" if d is None else d["skipped"]))
                    continue
                L.append(f"- {kind} ({d['input']}): eigenvalue shares KPC1 {100 * d['eigenvalue_shares'][0]:.1f}%, "
                         f"KPC2 {100 * d['eigenvalue_shares'][1]:.1f}%; gamma {d['gamma']:.3g} ({d['gamma_rule']}); "
                         f"fitted on {d['n_fit']} of {d['n_pool']} pooled samples (subsample seed {d['subsample_seed']})")
            L += [""] + ([f"![kernel PCA {name}]({figs['kpca'][name]})", ""] if name in figs.get("kpca", {}) else [])
    if result.get("skipped"):
        L += ["## Skipped", "", "What the logs were too short or too uniform for:", ""]
        L += [f"- {line}" for line in result["skipped"]] + [""]
    L += ["## Inputs", "", "| file | sha256 | task | model | policy | seed | steps |", "|---|---|---|---|---|---|---|"]
    L += [f"| {i['file']} | `{i['sha256']}` | {i['task']} | {i['model']} | {i['policy']} | {i['seed']} | {i['steps']} |"
          for i in result["inputs"]]
    return "\n".join(L) + "\n"


def precision_table(precision: dict) -> list[str]:
    """The runs' sensory-precision estimate over free generation (``metrics.json`` ``precision``,
    ``analysis.precision``): per task, policy and model, each observed joint's mean pi (free
    generation / interaction) and the unexplained innovation summed over the joints,
    unweighted and weighted by pi, over Thr_L."""
    from torobo_sim.analysis.precision import table_cells, table_header

    joints = next(m["joints"] for by_p in precision.values() for by_m in by_p.values() for m in by_m.values())
    head = ["task", "policy", "model", *table_header(joints)]
    L = ["Per task, policy and model (its seeds averaged), over the free-generation steps: each observed joint's "
         "mean precision pi (beside it, over the interaction steps), and the median unexplained innovation v "
         "summed over the joints, unweighted and weighted by pi, over the run's Thr_L (`analysis/precision.py`).", "",
         "| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
    for task, by_p in precision.items():
        for policy, by_m in by_p.items():
            for model, m in by_m.items():
                L.append("| " + " | ".join([task, policy, model, *table_cells(
                    m["pi_free"], m.get("pi_interaction"), m["innovation_over_thr_low"],
                    m["weighted_innovation_over_thr_low"])]) + " |")
    return L


def front_lines(task: str, front: dict) -> list[str]:
    """The conflict-autonomy table of a task (docs/learned_policy.md) and each policy against
    the study's rule, paired by model."""
    L = ["| policy | conflict C (N·m) [95% CI] | autonomy loss L_A [95% CI] | free high-w share | non-dominated |",
         "|---|---|---|---|---|"]
    for policy, row in sorted(front["policies"].items()):
        L.append(f"| {policy} | {fmt_ci(row['conflict'], 3)} | {fmt_ci(row['autonomy_loss'], 3)} | "
                 f"{fmt(row['free_high_share']['mean'], 3)} | {'yes' if policy in front['pareto'] else 'no'} |")
    if front["versus_rule"]:
        L += ["", "Against the study's rule (`adaptive`), paired by model (policy − rule):", "",
              "| policy | ΔC (N·m) [95% CI] | ΔL_A [95% CI] | better on both at once? |", "|---|---|---|---|"]
        for policy, vs in sorted(front["versus_rule"].items()):
            L.append(f"| {policy} | {fmt_ci(vs['conflict'], 3)} | {fmt_ci(vs['autonomy_loss'], 3)} | {vs['beats_both']} |")
    return L
