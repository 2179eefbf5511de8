"""``torobo-sim bench analyze``: time to read the logs against time to compute, on the
full experiment set in runs/full/ (the experiment commands of docs/experiments.md) if it holds logs, else on
a synthetic full-size set
(4 models x 3 tasks x 3 policies x 3000 steps, link transforms included, seed 0)."""

from __future__ import annotations

import statistics
import tempfile
import time
from pathlib import Path

from torobo_sim import paths

SYNTHETIC = {"models": 4, "policies": ("adaptive", "fixed-high", "fixed-low"), "steps": 3000, "seed": 0}


def _source(tmp: Path, quick: bool):
    runs_dir = paths.ROOT / "runs" / "full"
    if runs_dir.is_dir() and any(runs_dir.rglob("*.mcap")):
        return [runs_dir], f"{runs_dir} ({sum(1 for _ in runs_dir.rglob('*.mcap'))} logs)"
    from torobo_sim.analysis.synthetic import default_tasks, write_experiment

    spec = dict(SYNTHETIC, steps=1000 if quick else SYNTHETIC["steps"], tasks=default_tasks())
    t = time.perf_counter()
    write_experiment(tmp / "runs", models=spec["models"], tasks=spec["tasks"], policies=spec["policies"],
                     steps=spec["steps"], seed=spec["seed"], robot=True)
    return [tmp / "runs"], (f"synthetic: {spec['models']} models x {len(spec['tasks'])} tasks x "
                            f"{len(spec['policies'])} policies x {spec['steps']} steps with /tf, seed {spec['seed']} "
                            f"(written in {time.perf_counter() - t:.1f} s)")


def run(quick: bool) -> dict:
    from torobo_sim.analysis.pipeline import analyze

    repeats = 1 if quick else 3
    with tempfile.TemporaryDirectory(prefix="bench_analyze_") as tmp:
        tmp = Path(tmp)
        items, source = _source(tmp, quick)
        timings = []
        for i in range(repeats):
            t0 = time.perf_counter()
            r = analyze(items, tmp / f"out{i}")
            t = dict(r["timing"], total_s=time.perf_counter() - t0)
            timings.append(t)
    keys = ("read_s", "compute_s", "figures_s", "write_s", "total_s")
    med = {k: statistics.median(t[k] for t in timings) for k in keys}
    work = med["compute_s"] + med["figures_s"]
    print(f"source: {source}; {timings[0]['runs']} logs; median of {repeats} run(s)")
    print(f"{'stage':<28}{'median s':>10}")
    for k, label in zip(keys, ("read logs (MCAP decode)", "statistics + kernel PCA", "figures (PNG)",
                               "metrics.json + report.md", "total analyze")):
        print(f"{label:<28}{med[k]:>10.2f}")
    print(f"read / compute = {med['read_s'] / med['compute_s']:.2f}; read / (compute + figures) = {med['read_s'] / work:.2f}")
    return {"source": source, "runs": timings[0]["runs"], "repeats": repeats, "median": med,
            "read_over_compute": med["read_s"] / med["compute_s"], "read_over_compute_and_figures": med["read_s"] / work,
            "all": timings}
