"""Many runs of one task (models x policies x seeds) in parallel processes."""

from __future__ import annotations

import glob
import os
from concurrent.futures import ProcessPoolExecutor, as_completed
from pathlib import Path

from torobo_sim import paths
from torobo_sim.errors import UserError
from torobo_sim.fileio import check_output_path
from torobo_sim.policies import POLICIES, STUDY_POLICIES
from torobo_sim.runner.closed_loop import resolve_task, split_overrides


def run_file_name(task: str, model: str, policy: str, seed: int) -> str:
    """One run's log name in an experiment folder."""
    return f"{task}_{Path(model).stem}_{policy}_s{int(seed)}.mcap"


def find_models(protocol, pattern: str | None = None) -> list[str]:
    """The checkpoints ``pattern`` matches (default: every shipped model of the task's data),
    sorted; UserError if none."""
    pattern = pattern or str(paths.MODELS_DIR / f"{protocol.data}_seed*.pt")
    models = sorted(glob.glob(pattern))
    if not models:
        raise UserError(f"model pattern {pattern!r}: matches no checkpoint")
    return models


def plan_runs(task, models_glob: str | None, policies, out_dir, force: bool = False, overrides=None,
              seeds=(0,)):
    """The list of (model, policy, seed, out_path) jobs; every output and override checked
    before any run starts."""
    from torobo_sim.env.protocol import load_protocol

    protocol = load_protocol(resolve_task(task))
    split_overrides(protocol, overrides or {})
    models = find_models(protocol, models_glob)
    if not policies:
        raise UserError("policies: none given")
    for p in policies:
        if p not in POLICIES:
            raise UserError(f"unknown policy {p!r}: expected some of {', '.join(POLICIES)}")
    seeds = [int(s) for s in seeds]
    if not seeds or any(s < 0 for s in seeds):
        raise UserError(f"seeds {seeds}: expected one or more non-negative integers")
    for name, values in (("policy", policies), ("seed", seeds)):
        dup = sorted({v for v in values if list(values).count(v) > 1})
        if dup:
            raise UserError(f"{name} {dup[0]!r} given twice")
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    jobs = []
    for model in models:
        for policy in policies:
            for seed in seeds:
                out = out_dir / run_file_name(protocol.name, model, policy, seed)
                jobs.append((model, policy, seed, check_output_path(out, force)))
    return protocol, jobs


def _one(kwargs):
    import torch

    from torobo_sim.runner.closed_loop import run_episode

    torch.set_num_threads(1)
    return run_episode(**kwargs)


def run_parallel(jobs: list[dict], workers: int | None = None, desc: str = "runs", progress: bool = True):
    """``run_episode(**job)`` for every job, in parallel processes, one overall bar; returns
    the EpisodeResults in job order."""
    from tqdm import tqdm

    workers = max(1, min(workers or os.cpu_count() or 1, len(jobs)))
    results = [None] * len(jobs)
    with ProcessPoolExecutor(max_workers=workers) as ex, \
            tqdm(total=len(jobs), desc=desc, unit="run", disable=not progress) as bar:
        futures = {ex.submit(_one, j): i for i, j in enumerate(jobs)}
        for fut in as_completed(futures):
            results[futures[fut]] = fut.result()
            bar.update(1)
    return results


def _run_job(task, model, policy, out, seed, steps, force, overrides, position):
    import torch

    from torobo_sim.runner.progress import step_progress
    from torobo_sim.runner.closed_loop import run_episode

    torch.set_num_threads(1)
    label = f"{Path(model).stem} {policy} s{seed}"
    with step_progress(f"{label:<24}", position=position, leave=True, dynamic_ncols=True) as progress:
        res = run_episode(task, model, policy=policy, seed=seed, steps=steps, out_path=out, force=force,
                          overrides=overrides, progress=progress)
    return model, policy, seed, res


def run_experiment(task, models_glob=None, policies=STUDY_POLICIES, out_dir="runs", seeds=(0,), steps=None,
                   jobs=None, force=False, overrides=None):
    """Run every (model, policy, seed) of ``task``; returns a list of (model, policy, seed,
    EpisodeResult) in plan order."""
    from tqdm import tqdm

    _protocol, plan = plan_runs(task, models_glob, policies, out_dir, force, overrides, seeds)
    if jobs is not None and jobs < 1:
        raise UserError(f"jobs {jobs}: expected a positive number of processes")
    workers = max(1, min(jobs or os.cpu_count() or 1, len(plan)))
    results = []
    with ProcessPoolExecutor(max_workers=workers, initializer=tqdm.set_lock, initargs=(tqdm.get_lock(),)) as ex:
        futures = [ex.submit(_run_job, task, m, p, out, s, steps, force, overrides, i)
                   for i, (m, p, s, out) in enumerate(plan)]
        for fut in as_completed(futures):
            results.append(fut.result())
    order = {(m, p, s): i for i, (m, p, s, _) in enumerate(plan)}
    return sorted(results, key=lambda r: order[(r[0], r[1], r[2])])
