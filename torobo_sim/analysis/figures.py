"""The study's figures as PNG (matplotlib, no GUI): per-task time series with regime
shading, across-model bars with per-model dots and pair lines, and kernel PCA panels."""

from __future__ import annotations

from pathlib import Path

import numpy as np
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.figure import Figure
from matplotlib.patches import Patch

from torobo_sim.analysis import samples
from torobo_sim.analysis.metrics import LABELS, METRICS
from torobo_sim.analysis.report import fmt_ci
from torobo_sim.fileio import atomic_write
from torobo_sim.regime import HEX as REGIME_HEX

HIGH_COLOUR, LOW_COLOUR = REGIME_HEX["high"], REGIME_HEX["low"]
POLICY_COLOURS = {"adaptive": "#1f77b4", "fixed-high": HIGH_COLOUR, "fixed-low": LOW_COLOUR, "graded": "#9467bd"}
DPI = 110


def save_figure(fig: Figure, path: Path) -> Path:
    FigureCanvasAgg(fig)
    with atomic_write(path) as f:
        fig.savefig(f, dpi=DPI, format="png", bbox_inches="tight")
    return Path(path)


def _shade(ax, high: np.ndarray, free: np.ndarray | None = None) -> None:
    """High-w spans green, low-w orange (behind the data); free generation hatched grey."""
    x = np.arange(len(high) + 1) - 0.5
    trans = ax.get_xaxis_transform()
    ax.fill_between(x[:-1], 0, 1, where=high, step="post", color=HIGH_COLOUR, alpha=0.18, lw=0, transform=trans)
    ax.fill_between(x[:-1], 0, 1, where=~high, step="post", color=LOW_COLOUR, alpha=0.25, lw=0, transform=trans)
    if free is not None and free.any():
        ax.fill_between(x[:-1], 0.95, 1.0, where=free, step="post", color="0.4", alpha=0.6, lw=0, transform=trans)


def timeseries_figure(run, path: Path, joints: bool = False) -> Path:
    """One run: meta-prior w, window-mean reconstruction error E_r and excess torque over
    network steps, shaded by regime; with ``joints``, a top panel of the observed (solid)
    against the predicted (dashed) joint angles."""
    s = run.log.steps
    t = s["step"]
    high = samples.run_regimes(run)
    free = np.asarray(s["phase"]) == "free"
    reg = run.meta["regulation"]
    fig = Figure(figsize=(11, 9.5 if joints else 7))
    axes = list(fig.subplots(4 if joints else 3, 1, sharex=True,
                             gridspec_kw={"height_ratios": [2, 1, 1, 1] if joints else [1, 1, 1]}))
    if joints:
        ax = axes.pop(0)
        names = run.meta["observed_joints"] or [f"joint {i}" for i in range(4)]
        for i in range(4):
            ax.plot(t, s["x_obs"][:, i], color=f"C{i}", lw=1.1, label=names[i])
            ax.plot(t, s["x_pred"][:, i], color=f"C{i}", lw=0.8, ls="--", alpha=0.8)
        ax.set_ylabel("joint angle (normalised)")
        ax.legend(loc="upper right", fontsize=7, ncol=2, title="solid: observed, dashed: predicted",
                  title_fontsize=7)
        _shade(ax, high, free)
    axes[0].step(t, s["w"], where="post", color="k", lw=1)
    axes[0].set_yscale("log")
    axes[0].set_ylabel("meta-prior w")
    online = reg.get("er_signal") == "online" and "regulator_input" in s
    axes[1].plot(t, s["recon_error_avg"], color="C4", lw=0.8 if online else 1, alpha=0.5 if online else 1,
                 label="E_r (re-fitted window)" if online else "E_r")
    if online:  # the thresholds apply to what the regulator read
        axes[1].plot(t, s["regulator_input"], color="k", lw=1, label="E_r the regulator read (online)")
    for key, ls in (("thr_low", ":"), ("thr_high", "--")):
        if key in reg:
            axes[1].axhline(float(reg[key]), color="0.3", ls=ls, lw=0.8, label=f"{key} = {reg[key]}")
    axes[1].set_yscale("log")
    axes[1].set_ylabel("E_r (normalised units²)")
    axes[1].legend(loc="upper right", fontsize=8)
    axes[2].plot(t, s["excess_torque"], color="C3", lw=0.8)
    axes[2].set_ylabel("excess torque (N·m)")
    axes[2].set_xlabel("network step (10 Hz)")
    for ax in axes:
        _shade(ax, high, free)
        ax.set_xlim(t[0] - 0.5, t[-1] + 0.5)
    handles = [Patch(color=HIGH_COLOUR, alpha=0.4, label=f"high w (w = {run.w_high:g})"),
               Patch(color=LOW_COLOUR, alpha=0.5, label=f"low w (w = {run.w_low:g})")]
    if free.any():
        handles.append(Patch(color="0.4", alpha=0.6, label="free generation (no human; bar at top)"))
    fig.legend(handles=handles, loc="upper center", bbox_to_anchor=(0.5, 0.955), fontsize=8, ncol=len(handles),
               frameon=False)
    fig.suptitle(f"{run.task}: model {run.model}, policy {run.policy} ({run.path.name})", y=0.98)
    return save_figure(fig, path)


def _dots_and_lines(ax, positions, per_model: list[list]) -> None:
    """One dot per model at each position, a thin line joining a model's values."""
    values = np.array([[np.nan if v is None else v for v in col] for col in per_model], dtype=float).T
    jitter = np.linspace(-0.08, 0.08, values.shape[0]) if values.shape[0] > 1 else np.zeros(1)
    for k, row in enumerate(values):
        ax.plot(np.asarray(positions) + jitter[k], row, color="0.25", lw=0.8, marker="o", ms=3.5, zorder=3)


def _bar(ax, x, summary: dict, colour: str, width: float = 0.6) -> None:
    m = summary["mean"]
    if m is None:
        return
    yerr = None
    if summary.get("ci_low") is not None:
        yerr = [[m - summary["ci_low"]], [summary["ci_high"] - m]]
    ax.bar(x, m, color=colour, alpha=0.75, width=width, yerr=yerr, capsize=5, ecolor="k", zorder=2)


def regime_bars_figure(task: str, policy: str, effects: dict, path: Path) -> Path:
    """Across-model means per regime (bars), 95% CI (error bars), one dot per model and a
    line joining each model's high-w and low-w values; titles give the paired difference."""
    n_models = len(effects["models"])
    fig = Figure(figsize=(13, 7))
    axes = fig.subplots(2, 3).ravel()
    for ax, m in zip(axes, METRICS):
        e = effects[m]
        _bar(ax, 0, e["high"], HIGH_COLOUR)
        _bar(ax, 1, e["low"], LOW_COLOUR)
        _dots_and_lines(ax, [0, 1], [e["high"]["per_model"], e["low"]["per_model"]])
        ax.set_xticks([0, 1], ["high w", "low w"])
        ax.set_ylabel(LABELS[m], fontsize=8)
        ax.set_title(f"{m}\nhigh − low: {fmt_ci(e['diff_high_minus_low'], digits=3)}", fontsize=9)
    fig.suptitle(f"{task}, policy {policy}: across-model means, 95% Student-t CI (n = {n_models} models); "
                 "dots and lines: individual models")
    fig.tight_layout()
    return save_figure(fig, path)


def policy_bars_figure(task: str, comparison: dict, path: Path) -> Path:
    """Adaptive against each fixed policy on the pooled summary samples: bars (mean), CI
    error bars, one dot per model, lines joining a model's values across policies."""
    policies = ["adaptive"] + [k.removeprefix("adaptive_vs_") for k in comparison]
    fig = Figure(figsize=(13, 7))
    axes = fig.subplots(2, 3).ravel()
    for ax, m in zip(axes, METRICS):
        cols, titles = [], []
        for i, p in enumerate(policies):
            src = comparison[f"adaptive_vs_{policies[1]}"] if p == "adaptive" else comparison[f"adaptive_vs_{p}"]
            summ = src[m][p]
            _bar(ax, i, summ, POLICY_COLOURS.get(p, "0.6"))
            cols.append(summ["per_model"])
            if p != "adaptive":
                titles.append(f"ad − {p}: {fmt_ci(src[m]['diff_adaptive_minus_other'], digits=3)}")
        if len({len(c) for c in cols}) == 1:
            _dots_and_lines(ax, list(range(len(policies))), cols)
        ax.set_xticks(range(len(policies)), policies)
        ax.set_ylabel(LABELS[m], fontsize=8)
        ax.set_title(m + "\n" + "\n".join(titles), fontsize=8)
    fig.suptitle(f"{task}: policies compared (interaction samples as in the regime statistics), "
                 "means and 95% Student-t CI across models")
    fig.tight_layout()
    return save_figure(fig, path)


def kpca_figure(title: str, panels: list[dict], path: Path) -> Path:
    """Rows: tasks; columns: deterministic states (KPC1 vs KPC2) and outputs (KPC1 vs its
    one-step change). Points coloured by regime; axis labels give eigenvalue shares."""
    fig = Figure(figsize=(11, 4.6 * len(panels)))
    axes = np.atleast_2d(fig.subplots(len(panels), 2))
    for row, p in zip(axes, panels):
        for ax, kind in zip(row, ("states", "outputs")):
            d = p.get(kind)
            if d is None:
                ax.text(0.5, 0.5, "no embedding (not logged, or no spread)", ha="center", va="center", transform=ax.transAxes)
                ax.set_axis_off()
                continue
            high = d["high"]
            for mask, colour, label in ((high, HIGH_COLOUR, "high w"), (~high, LOW_COLOUR, "low w")):
                ax.scatter(d["x"][mask], d["y"][mask], s=4, color=colour, alpha=0.5, lw=0, label=label)
            sh = d["shares"]
            ax.set_xlabel(f"KPC1 ({100 * sh[0]:.1f}% of eigenvalues)")
            if kind == "states":
                ax.set_ylabel(f"KPC2 ({100 * sh[1]:.1f}% of eigenvalues)")
                ax.set_title(f"{p['task']}: deterministic states d (layers 1+2), model {p['model']}", fontsize=9)
            else:
                ax.set_ylabel("ΔKPC1 (one-step change of KPC1)")
                ax.set_title(f"{p['task']}: outputs (predicted X), model {p['model']}", fontsize=9)
            ax.legend(loc="best", fontsize=8, markerscale=3)
    fig.suptitle(title)
    fig.tight_layout()
    return save_figure(fig, path)


def dwell_figure(task: str, dwell: dict, path: Path) -> Path:
    """Histograms of the adaptive runs' dwell times per regime (log-spaced bins)."""
    fig = Figure(figsize=(8, 3.4))
    ax = fig.add_subplot()
    longest = max([1] + dwell["high"] + dwell["low"])
    bins = np.unique(np.geomspace(1, longest + 1, 30).astype(int))
    for key, colour in (("high", HIGH_COLOUR), ("low", LOW_COLOUR)):
        v = dwell[key]
        if v:
            ax.hist(v, bins=bins, histtype="step", lw=1.6, color=colour,
                    label=f"{key}-w: median {np.median(v):.0f} steps (n = {len(v)})")
    ax.axvline(10, color="k", ls=":", lw=1, label="10 steps")
    ax.set_xscale("log")
    ax.set_xlabel("dwell time (network steps)")
    ax.set_ylabel("regime episodes")
    bf = dwell["bounce_fraction"]
    ax.set_title(f"{task}, adaptive: dwell times (all runs); bounce-backs "
                 f"{dwell['n_bounce_backs']} of {dwell['n_high_to_low']} H→L"
                 + (f" ({100 * bf:.1f}%)" if bf is not None else ""), fontsize=9)
    ax.legend(fontsize=8)
    fig.tight_layout()
    return save_figure(fig, path)


def split_contrast_figure(task: str, by_primitive: dict, by_onset: dict, path: Path) -> Path:
    """Excess torque per regime within each primitive and each time-since-onset bin (means
    and CIs across models), with the low-w share of each cell."""
    fig = Figure(figsize=(13, 4.2))
    axes = fig.subplots(1, 2)
    for ax, split, title in ((axes[0], by_primitive, "by imposed primitive"),
                             (axes[1], by_onset, "by steps since interaction onset")):
        cells = list(split["cells"])
        for i, c in enumerate(cells):
            e = split["cells"][c]
            _bar(ax, i - 0.2, e["high"], HIGH_COLOUR, width=0.38)
            _bar(ax, i + 0.2, e["low"], LOW_COLOUR, width=0.38)
            share = e["low_share"]["mean"]
            ax.text(i, 0, f"low {100 * share:.0f}%" if share is not None else "", ha="center", va="bottom", fontsize=7)
        ax.set_xticks(range(len(cells)), [f"{c}\nΔ {fmt_ci(split['cells'][c]['diff_high_minus_low'], 2)}"
                                          for c in cells], fontsize=7)
        ax.set_ylabel(LABELS["excess_torque"], fontsize=8)
        ax.set_title(f"{task}, adaptive: excess torque {title} (green high w, orange low w)", fontsize=9)
    fig.tight_layout()
    return save_figure(fig, path)


def triggered_figure(task: str, triggered: dict, path: Path) -> Path:
    """Switch-triggered averages (across models, CI band) of excess torque, E_r, human force
    and human share around H->L and L->H switches."""
    from torobo_sim.analysis.confounds import TRIGGER_FIELDS

    names = {"excess_torque": "excess torque (N·m)", "recon_error_avg": "E_r (re-fitted)",
             "regulator_input": "E_r the regulator read", "human_force": "human force (N)",
             "human_share": "human share of gap"}
    fig = Figure(figsize=(17, 5.5))
    axes = fig.subplots(2, len(TRIGGER_FIELDS), sharex=True)
    for row, (kind, label, colour) in enumerate((("to_low", "H→L", LOW_COLOUR), ("to_high", "L→H", HIGH_COLOUR))):
        d = triggered[kind]
        lags = np.asarray(d["lags"])
        for ax, f in zip(axes[row], TRIGGER_FIELDS):
            m = np.array([np.nan if v is None else v for v in d[f]["mean"]], float)
            lo = np.array([np.nan if v is None else v for v in d[f]["ci_low"]], float)
            hi = np.array([np.nan if v is None else v for v in d[f]["ci_high"]], float)
            ax.plot(lags, m, color=colour)
            ax.fill_between(lags, lo, hi, color=colour, alpha=0.25, lw=0)
            ax.axvline(0, color="k", lw=0.8, ls=":")
            ax.set_title(f"{names[f]} around {label} (events/model {d['n_events_per_model']})", fontsize=8)
            if row == 1:
                ax.set_xlabel("steps from switch (0: first step under the new w)")
    fig.suptitle(f"{task}, adaptive: switch-triggered averages, across-model mean and 95% CI", fontsize=10)
    fig.tight_layout()
    return save_figure(fig, path)


def adaptive_vs_fixed_figure(task: str, comp: dict, path: Path) -> Path:
    """Excess torque of adaptive high-w steps against fixed-high at the same time since onset."""
    fig = Figure(figsize=(8, 3.6))
    ax = fig.add_subplot()
    bins = list(comp["bins"])
    for k, (key, colour, label) in enumerate((("adaptive_high", POLICY_COLOURS["adaptive"], "adaptive, high-w steps"),
                                               ("fixed_high", HIGH_COLOUR, "fixed-high"))):
        for i, b in enumerate(bins):
            _bar(ax, i + (k - 0.5) * 0.4, comp["bins"][b][key], colour, width=0.38)
        ax.bar([], [], color=colour, label=label)
    ax.set_xticks(range(len(bins)), [f"{b}\nΔ {fmt_ci(comp['bins'][b]['diff_adaptive_minus_fixed'], 2)}"
                                     for b in bins], fontsize=7)
    ax.set_xlabel("steps since interaction onset")
    ax.set_ylabel(LABELS["excess_torque"], fontsize=8)
    ax.set_title(f"{task}: adaptive high-w steps against fixed-high at the same time since onset", fontsize=9)
    ax.legend(fontsize=8)
    fig.tight_layout()
    return save_figure(fig, path)


def er_distribution_figure(name: str, high: dict, low: dict, regulation: dict | None, path: Path) -> Path:
    """Histograms of a calibration's E_r samples (``runner.calibration.er_samples``: fixed-high
    at onset and in free generation, fixed-low in interaction; log scale) with the thresholds."""
    fig = Figure(figsize=(7, 3.6))
    ax = fig.add_subplot()
    pooled = np.concatenate([v for v in (*high.values(), *low.values()) if v.size])
    bins = np.geomspace(max(pooled.min(), 1e-6), pooled.max(), 60)
    for data, label, color in ((high["onset"], "fixed-high, interaction onset", HIGH_COLOUR),
                               (high["free"], "fixed-high, free generation", "tab:gray"),
                               (low["interaction"], "fixed-low, interaction", LOW_COLOUR)):
        if data.size:
            ax.hist(data, bins=bins, histtype="step", lw=1.5, weights=np.full(data.size, 1.0 / data.size),
                    label=f"{label} (n = {data.size})", color=color)
    if regulation:
        for key, style in (("thr_high", "-"), ("thr_low", "--")):
            ax.axvline(regulation[key], color="k", ls=style, lw=1, label=f"{key} = {regulation[key]:.3g}")
    ax.set_xscale("log")
    ax.set_xlabel("E_r (window-mean reconstruction error, norm. units²)")
    ax.set_ylabel("share of samples per bin")
    signal = (regulation or {}).get("er_signal", "refit")
    ax.set_title(f"{name}: E_r of the preliminary runs ({signal} E_r)")
    ax.legend(fontsize=7)
    fig.tight_layout()
    return save_figure(fig, path)


def front_figure(task: str, front: dict, path: Path) -> Path:
    """Conflict (x) against autonomy loss (y), one point per policy: the mean across models
    with 95 % CI bars on both axes; the non-dominated policies joined by a line."""
    table = front["policies"]
    fig = Figure(figsize=(7.5, 5.5))
    ax = fig.subplots()
    for i, (policy, row) in enumerate(sorted(table.items())):
        c, la = row["conflict"], row["autonomy_loss"]
        if c["mean"] is None or la["mean"] is None:
            continue
        xerr = None if c["ci_low"] is None else [[c["mean"] - c["ci_low"]], [c["ci_high"] - c["mean"]]]
        yerr = None if la["ci_low"] is None else [[la["mean"] - la["ci_low"]], [la["ci_high"] - la["mean"]]]
        colour = POLICY_COLOURS.get(policy, f"C{(i + 4) % 10}")
        ax.errorbar([c["mean"]], [la["mean"]], xerr=xerr, yerr=yerr, fmt="o", color=colour, capsize=3,
                    label=f"{policy} (n = {c['n']})")
    pts = sorted((table[p]["conflict"]["mean"], table[p]["autonomy_loss"]["mean"]) for p in front["pareto"]
                 if table[p]["conflict"]["mean"] is not None and table[p]["autonomy_loss"]["mean"] is not None)
    if len(pts) > 1:
        ax.plot(*zip(*pts), color="0.5", lw=1, ls="--", zorder=0, label="non-dominated")
    ax.set_xlabel("conflict: mean excess torque during interaction (N·m)")
    ax.set_ylabel("autonomy loss of executed free generation (0: the PFSM's own)")
    ax.set_title(f"{task}: regulation policies, means and 95% Student-t CI across models", fontsize=9)
    ax.legend(fontsize=7, loc="best")
    fig.tight_layout()
    return save_figure(fig, path)
