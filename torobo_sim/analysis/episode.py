"""One episode at a glance, from its log: a per-regime summary table (demo, experiment)."""

from __future__ import annotations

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
