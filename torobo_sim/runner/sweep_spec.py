"""A sweep's spec (a TOML file; docs/sweeps.md), checked whole before any run starts, and its
plan: one ``RunPlan`` per run, with the run's key and whether a finished log already holds it.

    tasks = ["mytask"]                 # task names (files of tasks/) or task-file paths
    models = "models/pfsm_seed*.pt"    # a glob, or a list of paths/globs
    policies = ["adaptive"]
    seeds = [0, 1]
    steps = 600                        # optional: each task's length by default
    [grid]                             # every combination; keys are the --set keys
    "regulation.er_scale" = [0.5, 1.0, 2.0]
    "human.stiffness" = [200.0, 400.0]

Relative paths are taken from the current folder. A run's key is ``logs.metadata.run_key``;
a finished (not interrupted) log with the run's key at its path means the run is done.
"""

from __future__ import annotations

import dataclasses
import glob
import itertools
import tomllib
from dataclasses import dataclass, field
from pathlib import Path

from torobo_sim.errors import OutputExists, UserError
from torobo_sim.fileio import check_writable_folder, sha256_file
from torobo_sim.policies import policy_label, resolve_policy

SPEC_KEYS = ("tasks", "models", "policies", "seeds", "steps", "grid")
# The most runs one sweep may plan (tasks x models x policies x seeds x grid points), checked
# from the spec's list lengths before any grid point is built, any folder made or Ray started.
MAX_RUNS = 10_000
REQUIRED_KEYS = ("tasks", "models", "policies", "seeds")
_SINGULAR = {"tasks": "task", "policies": "policy", "seeds": "seed"}


@dataclass(frozen=True)
class RunPlan:
    """One run of a sweep: what to run, where its log goes, and its key."""

    task_file: Path
    task: str
    model: Path
    model_sha256: str
    policy: str
    seed: int
    steps: int
    overrides: dict
    grid: dict            # the grid values of this run (keys of the spec's [grid])
    out: Path
    key: str
    log_transforms: bool = True

    @property
    def label(self) -> str:
        point = " ".join(f"{k}={v}" for k, v in self.grid.items())
        return f"{self.task} {self.model.stem} {self.policy} s{self.seed}" + (f" {point}" if point else "")


@dataclass
class Plan:
    """Every run of a sweep; ``todo`` the ones to run, ``done`` those with a finished log."""

    runs: list[RunPlan]
    grid_keys: tuple[str, ...]
    out_dir: Path
    done: list[RunPlan] = field(default_factory=list)
    todo: list[RunPlan] = field(default_factory=list)


def read_spec(path) -> dict:
    """The spec file as a dict; one-line UserError for a missing or malformed file."""
    path = Path(path)
    if not path.is_file():
        raise UserError(f"{path}: no such sweep spec")
    try:
        return tomllib.loads(path.read_text())
    except (tomllib.TOMLDecodeError, UnicodeDecodeError) as e:
        raise UserError(f"{path}: not valid TOML ({e})") from None


def sweep_file_name(run: RunPlan) -> str:
    """A sweep run's log name: labels, then the key's first 12 hex digits (unique per run)."""
    return f"{run.task}_{run.model.stem}_{policy_label(run.policy)}_s{run.seed}_{run.key[:12]}.mcap"


def _list(where: str, name: str, value, kind) -> list:
    values = value if isinstance(value, list) else None
    if values is None or not all(isinstance(v, kind) and not isinstance(v, bool) for v in values):
        raise UserError(f"{where}: {name} = {value!r}: expected a list of {kind.__name__}")
    if not values:
        raise UserError(f"{where}: {name}: none given")
    dup = next((v for i, v in enumerate(values) if v in values[:i]), None)
    if dup is not None:
        raise UserError(f"{where}: {_SINGULAR.get(name, name)} {dup!r} given twice")
    return values


def find_model_files(where: str, models) -> list[Path]:
    """The checkpoints of a spec's ``models``: a glob, or a list of paths and globs; each
    must match something."""
    patterns = [models] if isinstance(models, str) else models
    if not isinstance(patterns, list) or not patterns or not all(isinstance(p, str) for p in patterns):
        raise UserError(f"{where}: models = {models!r}: expected a glob or a list of paths/globs")
    found = []
    for pattern in patterns:
        matches = sorted(glob.glob(pattern))
        if not matches:
            raise UserError(f"{where}: models {pattern!r} matches no checkpoint")
        found += [Path(m) for m in matches if Path(m) not in found]
    return found


def check_spec(spec: dict, where: str) -> dict:
    """The spec's values, checked and normalised (every problem a one-line UserError naming
    ``where`` and the key): tasks (files), models (paths), policies, seeds, steps, grid."""
    from torobo_sim.env.task import resolve_task

    unknown = sorted(set(spec) - set(SPEC_KEYS) - {"study"})  # a study file's [study] table: runner.study
    if unknown:
        raise UserError(f"{where}: unknown key {unknown[0]!r} (expected {', '.join(SPEC_KEYS)})")
    missing = [k for k in REQUIRED_KEYS if k not in spec]
    if missing:
        raise UserError(f"{where}: missing key {missing[0]!r}")
    tasks = [resolve_task(t) for t in _list(where, "tasks", spec["tasks"], str)]
    models = find_model_files(where, spec["models"])
    policies = _list(where, "policies", spec["policies"], str)
    for policy in policies:  # a name, or learned:PATH (the file read and checked)
        try:
            resolve_policy(policy)
        except UserError as e:
            raise UserError(f"{where}: {e}") from None
    seeds = _list(where, "seeds", spec["seeds"], int)
    if any(s < 0 for s in seeds):
        raise UserError(f"{where}: seeds {seeds}: expected non-negative integers")
    steps = spec.get("steps")
    if steps is not None and (isinstance(steps, bool) or not isinstance(steps, int) or steps <= 0):
        raise UserError(f"{where}: steps = {steps!r}: expected a positive integer")
    grid = spec.get("grid", {})
    if not isinstance(grid, dict):
        raise UserError(f"{where}: grid: expected a table of SECTION.KEY overrides, each with a list of values")
    if "grid" in spec and not grid:
        raise UserError(f"{where}: [grid] is empty (give each SECTION.KEY a list of values, or leave [grid] out)")
    for key, values in grid.items():
        if not isinstance(values, list):
            raise UserError(f"{where}: grid {key!r} = {values!r}: expected a list of values")
        if not values:
            raise UserError(f"{where}: grid {key!r} is empty")
    n = len(tasks) * len(models) * len(policies) * len(seeds)
    for values in grid.values():
        n *= len(values)
    if n > MAX_RUNS:
        sizes = " x ".join(str(len(x)) for x in (tasks, models, policies, seeds, *grid.values()))
        raise UserError(f"{where}: {sizes} = {n:,} runs, beyond the bound of {MAX_RUNS:,} runs per sweep "
                        "(split it into several sweeps)")
    return {"tasks": tasks, "models": models, "policies": policies, "seeds": seeds, "steps": steps, "grid": grid}


def grid_points(grid: dict) -> list[dict]:
    """Every combination of the grid's values, in the spec's key order (the last key fastest)."""
    keys = list(grid)
    return [dict(zip(keys, combo)) for combo in itertools.product(*(grid[k] for k in keys))]


def plan_sweep(spec: dict, out_dir, where: str = "spec", fixed: dict | None = None, name=sweep_file_name,
               force: bool = False, log_transforms: bool = True) -> Plan:
    """Check the spec and every run's overrides (``fixed`` ones plus its grid point), plan
    every run into ``out_dir`` and sort them into done and todo; nothing runs or is written
    but ``out_dir`` itself. Without ``force``, a log at a run's path that holds another run
    is an error; with it, every run is done again."""
    from torobo_sim.env.task import load_task
    from torobo_sim.pvrnn.checkpoint import load_model

    s = check_spec(spec, where)
    points = grid_points(s["grid"])
    protocols = {t: load_task(t) for t in s["tasks"]}
    for protocol in protocols.values():  # before any folder is made or Ray started
        if s["steps"] is not None and s["steps"] > protocol.total_steps:
            raise UserError(f"{where}: steps = {s['steps']}: {Path(protocol.path).name} has {protocol.total_steps} steps")
    for task_file, protocol in protocols.items():
        for point in points:
            try:
                load_task(protocol, {**(fixed or {}), **point})
            except UserError as e:
                raise UserError(f"{where}: grid {_point_text(point)}: {e}") from None
    data = {}
    for m in s["models"]:
        data[m] = load_model(m)[1].get("data")
    for task_file, protocol in protocols.items():
        wrong = next((m for m in s["models"] if data[m] != protocol.data), None)
        if wrong is not None:
            raise UserError(f"{where}: model {wrong} was trained on {data[wrong]!r} data, but {protocol.name} "
                            f"needs {protocol.data!r} models")
    out_dir = Path(out_dir)
    if out_dir.exists() and not out_dir.is_dir():
        raise UserError(f"{out_dir}: exists and is not a folder")
    if not out_dir.parent.is_dir():
        raise UserError(f"{out_dir.parent}: output folder's parent does not exist")
    out_dir.mkdir(exist_ok=True)
    check_writable_folder(out_dir)
    sha = {m: sha256_file(m) for m in s["models"]}
    runs = []
    for task_file, protocol in protocols.items():
        steps = int(s["steps"] or protocol.total_steps)
        for model in s["models"]:
            for policy in s["policies"]:
                for seed in s["seeds"]:
                    for point in points:
                        run = make_run(protocol, model, policy, seed, steps, {**(fixed or {}), **point},
                                       out_dir, grid=point, model_sha256=sha[model], log_transforms=log_transforms)
                        runs.append(dataclasses.replace(run, out=out_dir / name(run)))
    seen = {}
    for r in runs:
        if r.out in seen:
            raise UserError(f"{where}: runs {seen[r.out].label!r} and {r.label!r} would write one log {r.out}")
        seen[r.out] = r
    plan = Plan(runs=runs, grid_keys=tuple(s["grid"]), out_dir=out_dir)
    for r in runs:
        (plan.done if (not force and log_state(r) == "done") else plan.todo).append(r)
    return plan


def make_run(protocol, model, policy: str, seed: int, steps: int, overrides: dict, out, grid: dict | None = None,
             model_sha256: str | None = None, log_transforms: bool = True) -> RunPlan:
    """One run's plan (its key from ``logs.metadata.run_key``); ``protocol`` a loaded task."""
    from torobo_sim.logs.metadata import run_key

    sha = model_sha256 or sha256_file(model)
    return RunPlan(task_file=Path(protocol.path), task=protocol.name, model=Path(model), model_sha256=sha,
                   policy=policy, seed=int(seed), steps=int(steps), overrides=dict(overrides), grid=dict(grid or {}),
                   out=Path(out), key=run_key(protocol.sha256, sha, policy, seed, steps, overrides),
                   log_transforms=log_transforms)


def _point_text(point: dict) -> str:
    return ", ".join(f"{k} = {v!r}" for k, v in point.items()) or "(none)"


def log_state(run: RunPlan, check_key: bool = True) -> str:
    """'missing', 'done' (a finished log with the run's key), or 'interrupted' (the run's key,
    stopped early: run again); OutputExists for a log of another run at the run's path.
    ``check_key=False``: any log at the path counts as the run's (its name identifies it)."""
    from torobo_sim.logs import schema
    from torobo_sim.logs.reader import decode_record, read_metadata

    if not run.out.exists():
        return "missing"
    try:
        meta = read_metadata(run.out)
    except UserError:
        meta = {}
    if check_key and decode_record(meta.get(schema.RUN_METADATA, {})).get("run_key") != run.key:
        raise OutputExists(f"{run.out}: output file exists and holds another run (not {run.label})")
    return "interrupted" if "interrupted" in meta else "done"
