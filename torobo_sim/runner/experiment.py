"""``experiment``: a preset of the sweep (``runner.sweep``): one task, models x policies x
seeds, the same --set values for every run, logs named by their labels."""

from __future__ import annotations

import glob
from pathlib import Path

from torobo_sim import paths
from torobo_sim.errors import UserError
from torobo_sim.policies import STUDY_POLICIES, policy_label


def run_file_name(task: str, model: str, policy: str, seed: int) -> str:
    """One run's log name in an experiment folder."""
    return f"{task}_{Path(model).stem}_{policy_label(policy)}_s{int(seed)}.mcap"


def find_models(protocol, pattern: str | None = None) -> list[str]:
    """The checkpoints ``pattern`` matches (default: every shipped model of the task's data),
    sorted; UserError if none."""
    pattern = pattern or default_models(protocol)
    models = sorted(glob.glob(pattern))
    if not models:
        raise UserError(f"model pattern {pattern!r}: matches no checkpoint")
    return models


def default_models(protocol) -> str:
    """The glob of the shipped models trained on the task's data."""
    return str(paths.MODELS_DIR / f"{protocol.data}_seed*.pt")


def experiment_spec(task, models_glob=None, policies=STUDY_POLICIES, seeds=(0,), steps=None) -> dict:
    """The sweep spec of an experiment (no grid)."""
    from torobo_sim.env.task import load_task, resolve_task

    task_file = resolve_task(task)
    spec = {"tasks": [str(task_file)], "models": models_glob or default_models(load_task(task_file)),
            "policies": list(policies), "seeds": [int(s) for s in seeds]}
    if steps is not None:
        spec["steps"] = steps
    return spec


def run_experiment(task, models_glob=None, policies=STUDY_POLICIES, out_dir="runs", seeds=(0,), steps=None,
                   jobs=None, force=False, overrides=None, progress: bool = True, address=None):
    """Run every (model, policy, seed) of ``task`` (those without a finished log in
    ``out_dir``); returns (plan, outcomes) as ``runner.sweep.run_sweep``."""
    from torobo_sim.runner.sweep import run_sweep

    if jobs is not None and jobs < 1:
        raise UserError(f"jobs {jobs}: expected a positive number of processes")
    spec = experiment_spec(task, models_glob, policies, seeds, steps)
    return run_sweep(spec, out_dir, where="experiment", max_parallel=jobs, progress=progress,
                     fixed=overrides or {}, name=lambda r: run_file_name(r.task, r.model, r.policy, r.seed),
                     force=force, address=address)
