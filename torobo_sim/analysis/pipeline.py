"""``analyze``: logs in, metrics.json + report.md + figures out (reads MCAP logs only).

``run_pipeline`` is the skeleton that ``analyze`` and ``analysis.reproduction.reproduce``
share: check the output folder, read the logs, compute, draw the figures, write."""

from __future__ import annotations

import contextlib
import time
from pathlib import Path

from torobo_sim import __version__
from torobo_sim.analysis import confounds, figures, fronts, latent, metrics, report, samples
from torobo_sim.analysis.inputs import ensure_states, load_runs
from torobo_sim.analysis.precision import precision_summaries
from torobo_sim.analysis.output import check_out_dir, prepare_out_dir, staged_out_dir
from torobo_sim.fileio import write_json, write_text

OUTPUT_NAMES = ("metrics.json", "report.md", "figures")


def figure_run(runs, task):
    """The run whose time series is drawn for a task: the first model's adaptive run."""
    cands = [r for r in runs if r.task == task]
    adaptive = [r for r in cands if r.policy == metrics.ADAPTIVE]
    return sorted(adaptive or cands, key=lambda r: (r.model, r.policy, str(r.seed)))[0]


def compute(runs) -> dict:
    """Statistics and KPCA of a set of runs (no files written)."""
    result = {"generated_by": "torobo-sim analyze", "version": __version__,
              "numerics_versions": sorted({r.numerics for r in runs}),
              "inputs": [{"file": str(r.path), "sha256": r.sha256, "numerics_version": r.numerics, "task": r.task, "model": r.model,
                          "policy": r.policy, "seed": r.seed, "steps": len(r.log)} for r in runs],
              "rules": {"regime": "high where w >= sqrt(w_high * w_low) (run metadata 'regulation'), else low",
                        "replicates": "a model's runs under several seeds are averaged first; n = models",
                        "structured_tasks": sorted({r.task for r in runs if r.structured}),
                        "structured_summary": "phase == 'interaction', minus the first settle_steps steps under each new w",
                        "other_tasks_summary": "all steps", "settle_steps": samples.SETTLE_STEPS,
                        "ci": "95% Student-t across models (n = models); paired differences per model"},
              "metrics": list(metrics.METRICS)}
    result.update(metrics.analyse(runs))
    estimate = precision_summaries(runs)
    if estimate:  # only where a run logged the sensory-precision estimate: other results as before
        result["precision"] = estimate
    result["confounds"] = confounds.confounds(runs)
    result["fronts"] = fronts.fronts(runs)
    result["kpca"], kpca_panels = {}, {}
    tasks = {r.task for r in runs}
    for group in latent.groups(runs):
        k = latent.kpca_group(runs, [t for t in group if t in tasks])
        if k is not None:
            name = latent.group_name(k["tasks"])
            kpca_panels[name] = k.pop("panels")
            result["kpca"][name] = k
    result["skipped"] = skipped_parts(result)
    return result, kpca_panels


def has_contrast(effects: dict) -> bool:
    """Whether a task x policy's regime effects rest on any model with steps in both regimes."""
    return any(effects[m]["diff_high_minus_low"]["n"] > 0 for m in metrics.METRICS)


def has_events(confound: dict) -> bool:
    """Whether a task's adaptive runs hold any regime switch (for the switch-triggered means)."""
    return any(sum(confound["triggered"][k]["n_events_per_model"]) > 0 for k in ("to_low", "to_high"))


def skipped_parts(result: dict) -> list[str]:
    """One line per part of the analysis the logs were too short or too uniform for."""
    out = []
    for task, by_policy in sorted(result["regime_effects"].items()):
        for policy, e in sorted(by_policy.items()):
            if not has_contrast(e):
                out.append(f"{task} {policy}: no regime contrast (no model has summary steps under both high "
                           "and low w)")
    for task, c in sorted(result.get("confounds", {}).items()):
        if not has_events(c):
            out.append(f"{task}: no switch-triggered means (the adaptive runs never switch regime)")
        if not c["by_primitive"]["cells"] and not c["by_onset"]["cells"]:
            out.append(f"{task}: no split contrasts (no primitive or onset cell with steps in both regimes)")
    for name, k in sorted(result.get("kpca", {}).items()):
        for kind in ("states", "outputs"):
            d = k.get(kind)
            if d is not None and "skipped" in d:
                out.append(f"kernel PCA {name} {kind}: {d['skipped']}")
    return out


def draw(runs, result: dict, kpca_panels: dict, fig_dir: Path, rel: str = "figures", progress=None) -> dict:
    """All figures into ``fig_dir``; returns task -> kind -> relative path. ``progress``:
    optional ``progress(stage, done, total)``, told before each figure."""
    fig_dir.mkdir(exist_ok=True)
    out = {}
    drawn = [0]

    def tick(name: str) -> None:
        drawn[0] += 1
        if progress is not None:
            progress(f"figure {drawn[0]} ({name.removesuffix('_figure')})", 0, None)

    figures = _Told(tick)
    for task in sorted(result["regime_effects"]):
        f = out.setdefault(task, {})
        figures.timeseries_figure(figure_run(runs, task), fig_dir / f"{task}_timeseries.png")
        f["timeseries"] = f"{rel}/{task}_timeseries.png"
        if metrics.ADAPTIVE in result["regime_effects"][task] and has_contrast(
                result["regime_effects"][task][metrics.ADAPTIVE]):
            figures.regime_bars_figure(task, metrics.ADAPTIVE, result["regime_effects"][task][metrics.ADAPTIVE],
                                       fig_dir / f"{task}_regimes.png")
            f["regimes"] = f"{rel}/{task}_regimes.png"
        if result["policy_comparison"].get(task):
            figures.policy_bars_figure(task, result["policy_comparison"][task], fig_dir / f"{task}_policies.png")
            f["policies"] = f"{rel}/{task}_policies.png"
    for task, c in result.get("confounds", {}).items():
        f = out.setdefault(task, {})
        figures.dwell_figure(task, c["dwell"], fig_dir / f"{task}_dwell.png")
        f["dwell"] = f"{rel}/{task}_dwell.png"
        if c["by_primitive"]["cells"] or c["by_onset"]["cells"]:
            figures.split_contrast_figure(task, c["by_primitive"], c["by_onset"], fig_dir / f"{task}_split.png")
            f["split"] = f"{rel}/{task}_split.png"
        if has_events(c):
            figures.triggered_figure(task, c["triggered"], fig_dir / f"{task}_triggered.png")
            f["triggered"] = f"{rel}/{task}_triggered.png"
        if "adaptive_high_vs_fixed_high" in c:
            figures.adaptive_vs_fixed_figure(task, c["adaptive_high_vs_fixed_high"], fig_dir / f"{task}_vs_fixed.png")
            f["vs_fixed"] = f"{rel}/{task}_vs_fixed.png"
    for task, front in result.get("fronts", {}).items():
        figures.front_figure(task, front, fig_dir / f"{task}_front.png")
        out.setdefault(task, {})["front"] = f"{rel}/{task}_front.png"
    out["kpca"] = {}
    for name, panels in kpca_panels.items():
        fname = f"kpca_{name.replace('+', '_')}.png"
        k = result["kpca"][name]
        if all(k.get(kind) is None or "skipped" in k[kind] for kind in ("states", "outputs")):
            continue
        figures.kpca_figure(f"Kernel PCA (RBF), {name.replace('+', ' and ')} in one embedding; model {k['model']}",
                            panels, fig_dir / fname)
        out["kpca"][name] = f"{rel}/{fname}"
    return out


class _Told:
    """``analysis.figures`` with ``tick(name)`` called before each figure is drawn (progress)."""

    def __init__(self, tick):
        self._tick = tick

    def __getattr__(self, name):
        fn = getattr(figures, name)

        def told(*args, **kwargs):
            self._tick(name)
            return fn(*args, **kwargs)

        return told


def read_logs(items, allow_mixed: bool = False, progress=None) -> list:
    """All runs' step channels, plus the latent states of the runs the KPCA uses (only
    those: the states are half of a log's messages); logs of different numerics versions
    are refused unless ``allow_mixed`` (``inputs.check_numerics``)."""
    runs = load_runs(items, states=False, allow_mixed=allow_mixed, progress=progress)
    for group in latent.groups(runs):
        picked = latent.pick_runs(runs, group)[1]
        for i, r in enumerate(picked):
            if progress is not None:
                progress("reading latent states", i, len(picked))
            ensure_states(r)
    return runs


@contextlib.contextmanager
def into_folder(out_dir: Path, names, force: bool):
    """Write straight into ``out_dir``, made if missing (``output.prepare_out_dir``)."""
    yield prepare_out_dir(Path(out_dir), names, force)


def run_pipeline(items, out_dir, names, force: bool, write, generated_by: str = "torobo-sim analyze",
                 accept=None, folder=into_folder, allow_mixed: bool = False, progress=None) -> dict:
    """The skeleton of every analysis of a set of logs: refuse an output folder that holds
    ``names`` (unless ``force``) before any work, read the logs (``read_logs``), let
    ``accept(runs)`` refuse the set (it raises), compute (``generated_by`` recorded), then in
    the folder ``folder(out_dir, names, force)`` yields draw the figures into ``figures/``
    and ``write(folder, result, runs)`` the files. Returns the result with ``out`` (the
    folder) and ``timing`` (read_s, compute_s, figures_s, write_s, runs). Logs of different
    numerics versions are refused (``inputs.MixedNumerics``) unless ``allow_mixed``. ``progress``:
    optional ``progress(stage, done, total)`` (a command's bar), told at each stage."""

    def say(stage, done=0, total=None):
        if progress is not None:
            progress(stage, done, total)

    check_out_dir(Path(out_dir), names, force)  # before the work; the folder is made after it
    t0 = time.perf_counter()
    say("finding logs")
    runs = read_logs(items, allow_mixed, progress)
    if accept is not None:
        accept(runs)
    t1 = time.perf_counter()
    say("statistics and kernel PCA")
    result, panels = compute(runs)
    result["generated_by"] = generated_by
    t2 = time.perf_counter()
    with folder(Path(out_dir), names, force) as target:
        result["figures"] = draw(runs, result, panels, target / "figures", progress=progress)
        t3 = time.perf_counter()
        say("writing")
        write(target, result, runs)
    t4 = time.perf_counter()
    result["out"] = Path(out_dir)
    result["timing"] = {"read_s": t1 - t0, "compute_s": t2 - t1, "figures_s": t3 - t2, "write_s": t4 - t3,
                        "runs": len(runs)}
    return result


def _write_analysis(out_dir: Path, result: dict, _runs) -> None:
    write_json(out_dir / "metrics.json", result)
    write_text(out_dir / "report.md", report.render(result))


def analyze(items, out_dir, force: bool = False, allow_mixed: bool = False, progress=None) -> dict:
    """Read the logs, compute, write metrics.json, report.md and figures/ under out_dir
    (``run_pipeline``; ``output.staged_out_dir`` replaces the folder whole
    when it is complete). Returns the result with ``out`` and
    ``timing`` (read_s, compute_s, figures_s, write_s)."""
    return run_pipeline(items, out_dir, OUTPUT_NAMES, force, _write_analysis, folder=staged_out_dir,
                        allow_mixed=allow_mixed, progress=progress)
