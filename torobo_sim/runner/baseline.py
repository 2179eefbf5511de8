"""The excess-torque regression run (``regression_spec``): run it, measure its
log, and build the baseline with the two planted changes (human stiffness x2, controller
gains x0.5) that its tolerances must catch."""

from __future__ import annotations

import tempfile
from pathlib import Path

from torobo_sim import paths
from torobo_sim.errors import UserError


def regression_spec() -> dict:
    """The regression run: ``analysis.regression.RUN`` on the default task with its
    data's first shipped model (``models/<data>_seed0.pt``)."""
    from torobo_sim.analysis.regression import RUN
    from torobo_sim.env.task import default_task

    task = default_task()
    return {"task": task.name, "model": f"{task.data}_seed0.pt", **RUN}


def model_path(spec: dict, model: str | None = None) -> Path:
    """The regression run's checkpoint: ``model`` if given, else models/<spec's model>."""
    p = Path(model) if model else paths.MODELS_DIR / spec["model"]
    if not p.is_file():
        raise UserError(f"{p}: no such model checkpoint (the regression run needs it)")
    return p


def run_log(spec: dict, model: Path, out: Path, overrides: dict | None = None, transforms: bool = False) -> Path:
    """Run the regression spec's closed loop into the log ``out``."""
    from torobo_sim.runner.closed_loop import run_episode

    run_episode(spec["task"], model, policy=spec["policy"], seed=spec["seed"], steps=spec["steps"],
                out_path=out, overrides=overrides, log_transforms=transforms)
    return Path(out)


def metrics_of(log: Path) -> dict:
    from torobo_sim.analysis.inputs import load_run
    from torobo_sim.analysis.regression import regression_metrics

    return regression_metrics(load_run(log, states=False))


def measure(spec: dict, model: Path, overrides: dict | None = None, workdir=None) -> dict:
    """Run the regression spec (closed loop, no link transforms) and measure its log."""
    with tempfile.TemporaryDirectory(dir=workdir, prefix="regression_") as tmp:
        return metrics_of(run_log(spec, model, Path(tmp) / "run.mcap", overrides))


def planted_overrides(spec: dict) -> dict:
    """name -> overrides for the planted changes, from the task file's own values."""
    from torobo_sim.analysis.regression import PLANTED
    from torobo_sim.env.task import load_task

    protocol = load_task(spec["task"])
    base = {"human.stiffness": float(protocol.human.stiffness), "controller.gain_scale": 1.0}
    return {name: {key: base[key] * factor} for name, (key, factor) in PLANTED.items()}


def make_baseline(spec: dict, model: Path) -> dict:
    """Measure the spec's run and each planted change (3 runs); UserError if the tolerances
    do not catch a planted change. Returns the baseline file's contents."""
    from torobo_sim import __version__
    from torobo_sim.analysis.regression import TOLERANCES, compare
    from torobo_sim.fileio import sha256_file

    metrics = measure(spec, model)
    planted = {}
    for name, overrides in planted_overrides(spec).items():
        m = measure(spec, model, overrides)
        planted[name] = {"overrides": overrides, "metrics": m, "caught_by": compare(m, metrics)}
        if not planted[name]["caught_by"]:
            raise UserError(f"tolerances do not catch the planted change {name}: baseline not written")
    return {
        "description": "excess-torque regression: one short deterministic closed-loop run (tests/test_regression.py)",
        "generated_by": "torobo-sim baseline", "version": __version__,
        "run": dict(spec, model_sha256=sha256_file(model)),
        "metrics": metrics, "tolerances": TOLERANCES, "planted": planted,
    }
