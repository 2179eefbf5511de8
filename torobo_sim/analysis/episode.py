"""One episode at a glance, from its log: a per-regime summary and a time-series figure."""

from __future__ import annotations

import numpy as np

from torobo_sim.logs.reader import RunLog

SUMMARY_FIELDS = ("recon_error", "recon_error_avg", "kl_l1", "kl_l2", "pred_error", "excess_torque", "human_force")
HIGH_COLOUR, LOW_COLOUR = "#2ca02c", "#ff7f0e"  # high-w green, low-w orange


def high_w_mask(log: RunLog) -> np.ndarray:
    """True where the step ran under w_high (regime labels of method.md section 7)."""
    w_high = float(log.run.get("regulation", {}).get("w_high", np.max(log.steps["w"])))
    return np.isclose(log.steps["w"], w_high)


def regime_summary(log: RunLog) -> dict:
    """Means of the metrics per regime (all steps), the low-w fraction and the switch count."""
    high = high_w_mask(log)
    out = {"low_fraction": float(np.mean(~high)), "switches": int(np.sum(high[1:] != high[:-1])),
           "steps": len(log)}
    for name, mask in (("high", high), ("low", ~high)):
        out[name] = {f: float(np.nanmean(log.steps[f][mask])) if mask.any() else float("nan")
                     for f in SUMMARY_FIELDS}
        out[name]["n"] = int(mask.sum())
    return out


def format_regime_table(summary: dict) -> str:
    """The per-regime summary as an aligned text table."""
    rows = [f"{'metric':<16} {'high-w':>10} {'low-w':>10}", "-" * 38]
    for f in SUMMARY_FIELDS + ("n",):
        hi, lo = summary["high"][f], summary["low"][f]
        fmt = "{:>10d}" if f == "n" else "{:>10.4f}"
        rows.append(f"{f:<16} {fmt.format(hi)} {fmt.format(lo)}")
    rows.append(f"switches: {summary['switches']}, low-w fraction: {100 * summary['low_fraction']:.1f}%")
    return "\n".join(rows)


def shade_regimes(ax, steps: np.ndarray, high: np.ndarray) -> None:
    """Shade high-w spans green and low-w spans orange behind a time-series axis."""
    edges = np.flatnonzero(np.diff(high.astype(int))) + 1
    starts = np.concatenate([[0], edges])
    ends = np.concatenate([edges, [len(high)]])
    for a, b in zip(starts, ends):
        ax.axvspan(steps[a] - 0.5, steps[b - 1] + 0.5, color=HIGH_COLOUR if high[a] else LOW_COLOUR,
                   alpha=0.15, lw=0)


def episode_figure(log: RunLog, out_png, title: str | None = None) -> None:
    """Joint angles (observed and predicted), w, E_r and excess torque over time, with
    regime shading (high-w green, low-w orange) and interaction periods marked."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from matplotlib.patches import Patch

    s = log.steps
    t, high = s["step"], high_w_mask(log)
    names = log.run.get("observed_joints", [f"joint {i}" for i in range(4)])
    fig, axes = plt.subplots(4, 1, figsize=(11, 9), sharex=True, gridspec_kw={"height_ratios": [2.2, 1, 1, 1]})
    for i, c in enumerate(("C0", "C1", "C2", "C3")):
        axes[0].plot(t, s["x_obs"][:, i], color=c, lw=1.1, label=f"{names[i]} observed")
        axes[0].plot(t, s["x_pred"][:, i], color=c, lw=0.8, ls="--", alpha=0.8)
    axes[0].set_ylabel("joint angle\n(normalised)")
    axes[0].legend(loc="upper right", fontsize=7, ncol=2, title="solid: observed, dashed: predicted", title_fontsize=7)
    axes[1].step(t, s["w"], where="post", color="k", lw=1)
    axes[1].set_yscale("log")
    axes[1].set_ylabel("meta-prior w")
    axes[2].plot(t, s["recon_error_avg"], color="C4", lw=1)
    reg = log.run.get("regulation", {})
    for key, ls in (("thr_low", ":"), ("thr_high", "--")):
        if key in reg:
            axes[2].axhline(reg[key], color="grey", ls=ls, lw=0.8, label=key)
    axes[2].set_yscale("log")
    axes[2].set_ylabel("E_r")
    axes[2].legend(loc="upper right", fontsize=7)
    axes[3].plot(t, s["excess_torque"], color="C3", lw=1)
    axes[3].set_ylabel("excess torque\n(N·m)")
    axes[3].set_xlabel("network step (10 Hz)")
    interaction = s["phase"] == "interaction"
    for ax in axes:
        shade_regimes(ax, t, high)
        ax.grid(alpha=0.3)
    axes[3].fill_between(t, 0, 1, where=interaction, transform=axes[3].get_xaxis_transform(),
                         color="grey", alpha=0.12, step="mid")
    fig.legend(handles=[Patch(color=HIGH_COLOUR, alpha=0.3, label="high w"),
                        Patch(color=LOW_COLOUR, alpha=0.3, label="low w"),
                        Patch(color="grey", alpha=0.25, label="human interaction (bottom panel)")],
               loc="upper center", ncol=3, fontsize=8, bbox_to_anchor=(0.5, 0.995))
    run = log.run
    fig.suptitle(title or f"{run.get('task', '')} · {run.get('model', '')} · {run.get('policy', '')} · seed {run.get('seed', '')}",
                 y=0.965, fontsize=10)
    fig.tight_layout(rect=(0, 0, 1, 0.95))
    fig.savefig(out_png, dpi=110)
    plt.close(fig)
