"""``analyze DIR`` on a sweep folder: the regime effects per grid point, across models, from
the folder's index (``logs.index``; each row's summary is ``metrics.run_row`` of its log),
and the sensitivity figures.

Per task, policy and grid point, with the rules of ``metrics``: a model's runs under several
seeds are averaged first; the models are the replicates (n = models) of a Student-t mean and
95% CI; a regime effect is the paired high-w minus low-w difference per model. Quantities:
switches per run, the median dwell of each regime, and every metric's paired regime effect.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from torobo_sim import __version__
from torobo_sim.analysis import stats
from torobo_sim.analysis.metrics import METRICS
from torobo_sim.errors import UserError
from torobo_sim.fileio import write_json, write_text
from torobo_sim.logs.index import INDEX_NAME, read_index

PER_RUN = ("switches", "median_dwell_high", "median_dwell_low")
OUTPUT_NAMES = ("sweep.json", "sweep.md", "figures")


def sweep_axes(folder) -> list[str] | None:
    """The grid keys of a sweep folder's index (None if ``folder`` holds no index with a
    grid of more than one point)."""
    rows, keys = read_index(folder)
    if not rows or not keys:
        return None
    points = {tuple(r.get(k) for k in keys) for r in rows}
    return list(keys) if len(points) > 1 else None


def _model_means(rows: list[dict], column: str) -> dict:
    """model -> mean of ``column`` over that model's runs (finite values only; NaN if none)."""
    out = {}
    for model in sorted({r["model"] for r in rows}):
        v = np.array([r[column] for r in rows if r["model"] == model and r[column] is not None], dtype=float)
        v = v[np.isfinite(v)]
        out[model] = float(v.mean()) if v.size else float("nan")
    return out


def point_effects(rows: list[dict]) -> dict:
    """The across-model statistics of the done runs of one grid point (see the module)."""
    models = sorted({r["model"] for r in rows})
    out = {"models": models, "n_runs": len(rows)}
    for q in PER_RUN:
        per = _model_means(rows, q)
        out[q] = {**stats.mean_ci([per[m] for m in models]), "per_model": [per[m] for m in models]}
    for m in METRICS:
        hi, lo = _model_means(rows, f"{m}_high"), _model_means(rows, f"{m}_low")
        out[m] = stats.paired_difference([hi[k] for k in models], [lo[k] for k in models])
    return out


def sweep_effects(rows: list[dict], axes: list[str]) -> dict:
    """task -> policy -> list of {point, n_failed, effects} in grid order."""
    out = {}
    for task in sorted({r["task"] for r in rows}):
        for policy in sorted({r["policy"] for r in rows if r["task"] == task}):
            sel = [r for r in rows if r["task"] == task and r["policy"] == policy]
            points = sorted({tuple(r[k] for k in axes) for r in sel}, key=lambda p: tuple(map(_sort_key, p)))
            entries = []
            for p in points:
                at = [r for r in sel if tuple(r[k] for k in axes) == p]
                done = [r for r in at if r["status"] == "done"]
                entries.append({"point": dict(zip(axes, p)), "n_not_done": len(at) - len(done),
                                "effects": point_effects(done) if done else None})
            out.setdefault(task, {})[policy] = entries
    return out


def _sort_key(v):
    return (0, float(v)) if isinstance(v, (int, float)) else (1, str(v))


def analyze_sweep(folder, out_dir=None, force: bool = False, allow_mixed: bool = False) -> dict:
    """Read DIR's index, write sweep.json, sweep.md and figures/ into ``out_dir`` (default
    DIR/analysis); returns the result with its figures. The logs' numerics versions (their
    metadata) must agree unless ``allow_mixed`` (``inputs.check_numerics``)."""
    from torobo_sim.analysis.inputs import check_numerics, log_numerics
    from torobo_sim.analysis.output import staged_out_dir

    folder = Path(folder)
    axes = sweep_axes(folder)
    if axes is None:
        raise UserError(f"{folder}: no {INDEX_NAME} with a grid of two or more points")
    rows, _keys = read_index(folder)
    logs = [folder / r["path"] for r in rows if r.get("path") and (folder / r["path"]).is_file()]
    check_numerics([(p, log_numerics(p)) for p in logs], allow_mixed)
    out_dir = Path(out_dir) if out_dir else folder / "analysis"
    with staged_out_dir(out_dir, OUTPUT_NAMES, force) as stage:  # replaces out_dir whole when complete
        result = _write_sweep_analysis(folder, axes, rows, stage)
    result["out_dir"] = out_dir
    return result


def _write_sweep_analysis(folder: Path, axes, rows, out_dir: Path) -> dict:
    result = {"generated_by": "torobo-sim analyze (sweep)", "version": __version__, "folder": str(folder),
              "axes": axes, "rules": {"replicates": "a model's runs under several seeds are averaged first; n = models",
                                      "ci": "95% Student-t across models; regime effects paired per model (high minus low)"},
              "effects": sweep_effects(rows, axes)}
    fig_dir = out_dir / "figures"
    fig_dir.mkdir(exist_ok=True)
    result["figures"], result["skipped"] = {}, []
    for task, by_policy in result["effects"].items():
        for policy, entries in by_policy.items():
            path = fig_dir / f"sensitivity_{task}_{policy}.png"
            if len(axes) in (1, 2):
                sensitivity_figure(task, policy, axes, entries, path)
                result["figures"][f"{task}/{policy}"] = f"figures/{path.name}"
            else:
                result["skipped"].append(f"{task} {policy}: {len(axes)} grid axes; figures are drawn for one or two")
    write_json(out_dir / "sweep.json", _clean(result))
    write_text(out_dir / "sweep.md", render(result))
    return result


def _clean(x):
    """JSON-ready: NaN and inf as None, numpy scalars as Python numbers."""
    if isinstance(x, dict):
        return {k: _clean(v) for k, v in x.items()}
    if isinstance(x, (list, tuple)):
        return [_clean(v) for v in x]
    if isinstance(x, np.generic):
        x = x.item()
    if isinstance(x, float) and not np.isfinite(x):
        return None
    return x


def _fmt(s: dict | None, digits: int = 3) -> str:
    if not s or s.get("mean") is None or not np.isfinite(s["mean"]):
        return "n/a"
    if s.get("ci_low") is None:
        return f"{s['mean']:.{digits}g}"
    return f"{s['mean']:.{digits}g} [{s['ci_low']:.{digits}g}, {s['ci_high']:.{digits}g}]"


def render(result: dict) -> str:
    """sweep.md: one table per task and policy, one row per grid point."""
    axes = result["axes"]
    lines = [f"# Sweep analysis: {result['folder']}", "",
             "Per grid point: mean and 95% Student-t CI across models (a model's seeds averaged first); "
             "regime effects are paired high-w minus low-w differences per model.", ""]
    for task, by_policy in result["effects"].items():
        for policy, entries in by_policy.items():
            lines += [f"## {task}, {policy}", "",
                      "| " + " | ".join(axes) + " | runs | switches per run | median dwell high-w | median dwell low-w "
                      "| excess torque, high − low (N·m) | E_r, high − low |",
                      "|" + "---|" * (len(axes) + 6)]
            for e in entries:
                eff = e["effects"] or {}
                runs = f"{eff.get('n_runs', 0)}" + (f" (+{e['n_not_done']} not done)" if e["n_not_done"] else "")
                cells = [str(e["point"][a]) for a in axes] + [runs] + [
                    _fmt(eff.get(q)) for q in PER_RUN] + [_fmt(eff.get("excess_torque")), _fmt(eff.get("recon_error_avg"))]
                lines.append("| " + " | ".join(cells) + " |")
            lines.append("")
    for s in result.get("skipped", []):
        lines.append(f"Skipped: {s}")
    return "\n".join(lines) + "\n"


# ----------------------------------------------------------------------------- figures

PANELS = (("switches", "switches per run"), ("median_dwell_high", "median dwell, high-w (steps)"),
          ("median_dwell_low", "median dwell, low-w (steps)"),
          ("excess_torque", "excess torque effect, high − low (N·m)"))


def _stat(e: dict, q: str) -> tuple[float, float, float]:
    s = (e["effects"] or {}).get(q) or {}
    f = [s.get(k) for k in ("mean", "ci_low", "ci_high")]
    return tuple(float("nan") if v is None else float(v) for v in f)


def sensitivity_figure(task: str, policy: str, axes: list[str], entries: list[dict], out: Path) -> Path:
    """Two axes: a heatmap per quantity (cells annotated with mean and CI; the effect's
    cells starred where the CI excludes zero). One axis: lines with CI bars."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axs = plt.subplots(1, len(PANELS), figsize=(4.2 * len(PANELS), 3.6), constrained_layout=True)
    if len(axes) == 1:
        x = [e["point"][axes[0]] for e in entries]
        pos = np.arange(len(x))
        for ax, (q, title) in zip(axs, PANELS):
            m, lo, hi = np.array([_stat(e, q) for e in entries]).T
            err = np.vstack([m - lo, hi - m])
            ax.errorbar(pos, m, yerr=np.where(np.isfinite(err), err, 0), marker="o", capsize=3)
            if q in METRICS:
                ax.axhline(0, color="0.6", lw=0.8)
            ax.set_xticks(pos, [str(v) for v in x])
            ax.set_xlabel(axes[0])
            ax.set_title(title, fontsize=9)
    else:
        xs = sorted({e["point"][axes[1]] for e in entries}, key=_sort_key)
        ys = sorted({e["point"][axes[0]] for e in entries}, key=_sort_key)
        for ax, (q, title) in zip(axs, PANELS):
            grid = np.full((len(ys), len(xs)), np.nan)
            text = {}
            for e in entries:
                i, j = ys.index(e["point"][axes[0]]), xs.index(e["point"][axes[1]])
                m, lo, hi = _stat(e, q)
                grid[i, j] = m
                star = "*" if q in METRICS and np.isfinite(lo) and (lo > 0 or hi < 0) else ""
                ci = f"\n[{lo:.3g}, {hi:.3g}]" if np.isfinite(lo) else ""
                text[i, j] = "n/a" if not np.isfinite(m) else f"{m:.3g}{star}{ci}"
            if q in METRICS:
                lim = np.nanmax(np.abs(grid)) if np.isfinite(grid).any() else 1.0
                im = ax.imshow(grid, cmap="RdBu_r", vmin=-lim, vmax=lim, origin="lower", aspect="auto")
            else:
                im = ax.imshow(grid, cmap="viridis", origin="lower", aspect="auto")
            for (i, j), t in text.items():  # dark text on light cells, light on dark
                v = im.norm(grid[i, j]) if np.isfinite(grid[i, j]) else 0.5
                light = abs(v - 0.5) < 0.3 if q in METRICS else v > 0.55
                ax.text(j, i, t, ha="center", va="center", fontsize=7, color="k" if light else "w")
            ax.set_xticks(range(len(xs)), [str(v) for v in xs])
            ax.set_yticks(range(len(ys)), [str(v) for v in ys])
            ax.set_xlabel(axes[1])
            ax.set_ylabel(axes[0])
            ax.set_title(title, fontsize=9)
            fig.colorbar(im, ax=ax, shrink=0.8)
    n = max((len((e["effects"] or {}).get("models", [])) for e in entries), default=0)
    fig.suptitle(f"{task}, {policy}: mean and 95% CI across {n} models"
                 + ("; * CI excludes 0" if len(axes) == 2 else ""), fontsize=10)
    fig.savefig(out, dpi=90)
    plt.close(fig)
    return out

