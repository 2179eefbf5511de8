"""What the pooled regime contrast hides (reads logs only): how long each regime lasts, where
low w falls (which primitive, how long after the human took hold), what happens around a
switch, and whether the adaptive policy's high-w steps are like fixed-high ones at the same
time since onset.

Every statistic is aggregated within model first (a model's seeds and events pooled), then
across models (n = models, Student-t CIs, as in ``metrics``).
"""

from __future__ import annotations

import warnings

import numpy as np

from torobo_sim.analysis import samples, stats
from torobo_sim.analysis.inputs import finite_or_none

ONSET_BINS = (0, 20, 50, 100, 200, 10_000)  # steps since the human took hold: [lo, hi)
TRIGGER_WINDOW = (-20, 40)                   # steps around a switch
TRIGGER_FIELDS = ("excess_torque", "recon_error_avg", "regulator_input", "human_force", "human_share")
PRIMITIVES = ("A", "B", "C", "D")


def time_since_onset(phase) -> np.ndarray:
    """Steps since the current interaction segment began (0 at its first step); -1 in free
    generation."""
    inter = np.asarray(phase) == "interaction"
    out = np.full(inter.size, -1, dtype=int)
    count = -1
    for t, on in enumerate(inter):
        count = count + 1 if on else -1
        out[t] = count
    return out


def onset_bin_labels() -> list[str]:
    return [f"{lo}-{hi}" if hi < 10_000 else f"{lo}+" for lo, hi in zip(ONSET_BINS[:-1], ONSET_BINS[1:])]


def _by_model(runs):
    out = {}
    for r in runs:
        out.setdefault(r.model, []).append(r)
    return out


def _columns(run):
    return (run.log.steps, *samples.run_samples(run))


def dwell_distribution(runs) -> dict:
    """Pooled dwell lengths per regime and the bounce-back totals of a set of runs."""
    d = {"high": [], "low": []}
    bounces = to_low = 0
    for r in runs:
        high = samples.run_regimes(r)
        for k, v in samples.regime_dwells(high).items():
            d[k] += v.tolist()
        b, n = samples.bounce_backs(high)
        bounces, to_low = bounces + b, to_low + n
    return {"high": d["high"], "low": d["low"], "n_bounce_backs": bounces, "n_high_to_low": to_low,
            "bounce_fraction": bounces / to_low if to_low else None}


def _contrast(runs, cell_of, order=None) -> dict:
    """Per cell: across-model high/low means of excess torque over the summary samples in
    that cell, the paired high - low difference and the low-w share of the cell's steps."""
    per_model = {}
    for model, rs in _by_model(runs).items():
        acc = {}
        for r in rs:
            s, high, keep = _columns(r)
            cells = cell_of(r, s)
            tq = np.asarray(s["excess_torque"], float)
            for c in set(cells[keep]) - {None, ""}:
                m = keep & (cells == c)
                a = acc.setdefault(c, {"high": [], "low": [], "low_share": []})
                a["high"].append(tq[m & high].mean() if np.any(m & high) else np.nan)
                a["low"].append(tq[m & ~high].mean() if np.any(m & ~high) else np.nan)
                a["low_share"].append(np.mean(~high[m]))
        per_model[model] = {c: {k: float(np.nanmean(v)) if np.any(np.isfinite(v)) else np.nan for k, v in a.items()}
                            for c, a in acc.items()}
    models = sorted(per_model)
    present = {c for v in per_model.values() for c in v}
    cells = [c for c in order if c in present] if order else sorted(present, key=str)
    out = {"models": models, "cells": {}}
    for c in cells:
        hi = [per_model[m].get(c, {}).get("high", np.nan) for m in models]
        lo = [per_model[m].get(c, {}).get("low", np.nan) for m in models]
        share = [per_model[m].get(c, {}).get("low_share", np.nan) for m in models]
        out["cells"][str(c)] = {"high": stats.mean_ci(hi), "low": stats.mean_ci(lo),
                                "diff_high_minus_low": stats.paired_difference(hi, lo),
                                "low_share": stats.mean_ci(share)}
    return out


def contrast_by_primitive(runs) -> dict:
    """The excess-torque regime contrast within each imposed primitive."""
    return _contrast(runs, lambda r, s: np.where(np.isin(s["primitive"], PRIMITIVES), s["primitive"], ""))


def _onset_cell(r, s):
    t = time_since_onset(s["phase"])
    labels = np.array([""] + onset_bin_labels(), dtype=object)
    idx = np.digitize(t, ONSET_BINS)  # 0 for t < 0 (free generation)
    idx[t < 0] = 0
    return labels[np.minimum(idx, len(labels) - 1)]


def contrast_by_onset(runs) -> dict:
    """The excess-torque regime contrast within each bin of time since interaction onset."""
    return _contrast(runs, _onset_cell, onset_bin_labels())


def switch_triggered(runs, kind: str) -> dict:
    """Averages of ``TRIGGER_FIELDS`` from TRIGGER_WINDOW[0] to TRIGGER_WINDOW[1] steps around
    each ``kind`` switch ('to_low': H->L, 'to_high': L->H; lag 0 = the first step under the
    new w), per model over its events, then across models (mean and CI per lag)."""
    lags = np.arange(TRIGGER_WINDOW[0], TRIGGER_WINDOW[1] + 1)
    per_model, n_events = {f: [] for f in TRIGGER_FIELDS}, []
    for model, rs in sorted(_by_model(runs).items()):
        windows = {f: [] for f in TRIGGER_FIELDS}
        for r in rs:
            s, high, _ = _columns(r)
            steps = samples.transition_steps(high)
            steps = steps[~high[steps]] if kind == "to_low" else steps[high[steps]]
            for f in TRIGGER_FIELDS:
                v = np.asarray(s[f], float) if f in s else np.full(high.size, np.nan)
                for t0 in steps:
                    idx = t0 + lags
                    ok = (idx >= 0) & (idx < v.size)
                    w = np.full(lags.size, np.nan)
                    w[ok] = v[idx[ok]]
                    windows[f].append(w)
        n_events.append(len(windows[TRIGGER_FIELDS[0]]))
        for f in TRIGGER_FIELDS:
            per_model[f].append(np.nanmean(windows[f], axis=0) if windows[f] else np.full(lags.size, np.nan))
    out = {"lags": lags.tolist(), "n_events_per_model": n_events}
    for f in TRIGGER_FIELDS:
        arr = np.array(per_model[f]) if per_model[f] else np.zeros((0, lags.size))
        rows = [stats.mean_ci(arr[:, i]) for i in range(lags.size)] if arr.size else []
        out[f] = {"mean": [finite_or_none(r["mean"]) for r in rows],
                  "ci_low": [finite_or_none(r["ci_low"]) for r in rows],
                  "ci_high": [finite_or_none(r["ci_high"]) for r in rows]}
    return out


def adaptive_high_vs_fixed_high(adaptive, fixed_high) -> dict:
    """Per onset bin: excess torque of the adaptive policy's high-w interaction steps against
    fixed-high's interaction steps at the same time since onset; paired across models."""
    labels = onset_bin_labels()

    def per_model(runs, high_only):
        out = {}
        for model, rs in _by_model(runs).items():
            vals = {b: [] for b in labels}
            for r in rs:
                s, high, _ = _columns(r)
                cells = _onset_cell(r, s)
                tq = np.asarray(s["excess_torque"], float)
                for b in labels:
                    m = (cells == b) & (high if high_only else True)
                    vals[b].append(tq[m].mean() if np.any(m) else np.nan)
            out[model] = {b: float(np.nanmean(v)) if np.any(np.isfinite(v)) else np.nan for b, v in vals.items()}
        return out

    a, f = per_model(adaptive, True), per_model(fixed_high, False)
    models = sorted(set(a) & set(f))
    out = {"models": models, "bins": {}}
    for b in labels:
        x = [a[m][b] for m in models]
        y = [f[m][b] for m in models]
        if not np.any(np.isfinite(x)) and not np.any(np.isfinite(y)):
            continue  # no step of the task lies this long after an onset
        out["bins"][b] = {"adaptive_high": stats.mean_ci(x), "fixed_high": stats.mean_ci(y),
                          "diff_adaptive_minus_fixed": stats.paired_difference(x, y)}
    return out


def confounds(runs) -> dict:
    """All of the above per task, from the adaptive runs (and the fixed-high runs)."""
    with warnings.catch_warnings():  # empty cells (a regime absent from a cell) are NaN by design
        warnings.simplefilter("ignore", RuntimeWarning)
        return _confounds(runs)


def _confounds(runs) -> dict:
    out = {}
    for task in sorted({r.task for r in runs}):
        adaptive = [r for r in runs if r.task == task and r.policy == "adaptive"]
        if not adaptive:
            continue
        fixed_high = [r for r in runs if r.task == task and r.policy == "fixed-high"]
        t = {"dwell": dwell_distribution(adaptive), "by_primitive": contrast_by_primitive(adaptive),
             "by_onset": contrast_by_onset(adaptive),
             "triggered": {k: switch_triggered(adaptive, k) for k in ("to_low", "to_high")}}
        if fixed_high:
            t["adaptive_high_vs_fixed_high"] = adaptive_high_vs_fixed_high(adaptive, fixed_high)
        out[task] = t
    return out
