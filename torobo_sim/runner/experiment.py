"""Many runs of one task (models x policies) in parallel processes, one progress bar each."""

from __future__ import annotations

import glob
import os
from concurrent.futures import ProcessPoolExecutor, as_completed
from pathlib import Path

from torobo_sim import paths
from torobo_sim.errors import UserError
from torobo_sim.fileio import check_output_path
from torobo_sim.runner.closed_loop import POLICIES, STUDY_POLICIES, resolve_task, split_overrides


def plan_runs(task, models_glob: str | None, policies, out_dir, force: bool = False, overrides=None):
    """The list of (model, policy, out_path) jobs; every output and override checked before
    any run starts."""
    from torobo_sim.env.protocol import load_protocol

    protocol = load_protocol(resolve_task(task))
    split_overrides(protocol, overrides or {})
    pattern = models_glob or str(paths.MODELS_DIR / f"{protocol.data}_seed*.pt")
    models = sorted(glob.glob(pattern))
    if not models:
        raise UserError(f"model pattern {pattern!r}: matches no checkpoint")
    for p in policies:
        if p not in POLICIES:
            raise UserError(f"unknown policy {p!r}: expected some of {', '.join(POLICIES)}")
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    jobs = []
    for model in models:
        for policy in policies:
            out = out_dir / f"{protocol.name}_{Path(model).stem}_{policy}.mcap"
            jobs.append((model, policy, check_output_path(out, force)))
    return protocol, jobs


def _run_job(task, model, policy, out, seed, steps, force, overrides, position):
    import torch

    from torobo_sim.runner.progress import step_progress
    from torobo_sim.runner.closed_loop import run_episode

    torch.set_num_threads(1)
    label = f"{Path(model).stem} {policy}"
    with step_progress(f"{label:<24}", position=position, leave=True, dynamic_ncols=True) as progress:
        res = run_episode(task, model, policy=policy, seed=seed, steps=steps, out_path=out, force=force,
                          overrides=overrides, progress=progress)
    return model, policy, res


def run_experiment(task, models_glob=None, policies=STUDY_POLICIES, out_dir="runs", seed=0, steps=None,
                   jobs=None, force=False, overrides=None):
    """Run every (model, policy) of ``task``; returns a list of (model, policy, EpisodeResult)."""
    from tqdm import tqdm

    _protocol, plan = plan_runs(task, models_glob, policies, out_dir, force, overrides)
    workers = max(1, min(jobs or os.cpu_count() or 1, len(plan)))
    results = []
    with ProcessPoolExecutor(max_workers=workers, initializer=tqdm.set_lock, initargs=(tqdm.get_lock(),)) as ex:
        futures = [ex.submit(_run_job, task, m, p, out, seed, steps, force, overrides, i)
                   for i, (m, p, out) in enumerate(plan)]
        for fut in as_completed(futures):
            results.append(fut.result())
    order = {(m, p): i for i, (m, p, _) in enumerate(plan)}
    return sorted(results, key=lambda r: order[(r[0], r[1])])
