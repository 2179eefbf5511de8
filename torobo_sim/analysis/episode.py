"""One episode at a glance, from its log: a per-regime summary table (demo, experiment)."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from torobo_sim.analysis.samples import regime_means, run_regimes, transition_steps

SUMMARY_FIELDS = ("recon_error", "recon_error_avg", "kl_l1", "kl_l2", "pred_error", "excess_torque", "human_force")


def regime_summary(run) -> dict:
    """Means of the metrics per regime over all steps of an ``analysis.inputs.Run``, the
    low-w fraction and the switch count."""
    s = run.log.steps
    high = run_regimes(run)
    out = {"low_fraction": float(np.mean(~high)), "switches": len(transition_steps(high)), "steps": len(high)}
    means = {f: regime_means(s[f], high) for f in SUMMARY_FIELDS}
    for name, mask in (("high", high), ("low", ~high)):
        out[name] = {f: float("nan") if means[f][name][0] is None else means[f][name][0] for f in SUMMARY_FIELDS}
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


def experiment_table(runs) -> str:
    """One line per finished run of an experiment, read from its log (``regime_summary``):
    ``runs`` are (log path, model name, policy, seed, wall seconds or None for a run finished
    before); runs without a log are left out."""
    from torobo_sim.analysis.inputs import load_run

    header = (f"{'model':<14} {'policy':<11} {'seed':>4} {'steps':>5} {'switch':>6} {'low-w %':>7} {'E_r hi':>8} "
              f"{'E_r lo':>8} {'tau_ex hi':>9} {'tau_ex lo':>9} {'wall s':>7}")
    lines = [header, "-" * len(header)]
    for path, model, policy, seed, wall_s in runs:
        if not Path(path).is_file():
            continue
        s = regime_summary(load_run(path, states=False))
        hi, lo = s["high"], s["low"]
        w = f"{wall_s:>7.1f}" if wall_s is not None else f"{'before':>7}"
        lines.append(f"{model:<14} {policy:<11} {seed:>4} {s['steps']:>5} {s['switches']:>6} "
                     f"{100 * s['low_fraction']:>7.1f} {hi['recon_error_avg']:>8.4f} {lo['recon_error_avg']:>8.4f} "
                     f"{hi['excess_torque']:>9.3f} {lo['excess_torque']:>9.3f} {w}")
    return "\n".join(lines)
