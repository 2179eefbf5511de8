"""``torobo-sim baseline``: regenerate analysis/baseline.json on purpose: rerun the short
deterministic regression run, measure it, and check that the tolerances still catch the
two planted changes (human stiffness x2, controller gains x0.5) before writing."""

from __future__ import annotations

import tempfile
from pathlib import Path


def configure(p):
    from torobo_sim import paths

    p.add_argument("--out", default=str(paths.ANALYSIS_DIR / "baseline.json"), metavar="FILE",
                   help="baseline file (default: analysis/baseline.json)")
    p.add_argument("--model", help="checkpoint (default: models/<the regression run's model>)")
    p.add_argument("--force", action="store_true", help="overwrite an existing baseline")


def model_path(spec: dict, model: str | None = None) -> Path:
    from torobo_sim import paths
    from torobo_sim.errors import UserError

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
    from torobo_sim.env.protocol import load_protocol
    from torobo_sim.runner.closed_loop import resolve_task

    protocol = load_protocol(resolve_task(spec["task"]))
    base = {"human.stiffness": float(protocol.human["stiffness"]), "controller.gain_scale": 1.0}
    return {name: {key: base[key] * factor} for name, (key, factor) in PLANTED.items()}


def run(args):
    import time

    from torobo_sim import __version__
    from torobo_sim.analysis.regression import RUN_SPEC, TOLERANCES, compare
    from torobo_sim.errors import UserError
    from torobo_sim.fileio import check_output_path, sha256_file, write_json

    out = check_output_path(args.out, args.force)
    model = model_path(RUN_SPEC, args.model)
    t0 = time.perf_counter()
    metrics = measure(RUN_SPEC, model)
    planted = {}
    for name, overrides in planted_overrides(RUN_SPEC).items():
        m = measure(RUN_SPEC, model, overrides)
        planted[name] = {"overrides": overrides, "metrics": m, "caught_by": compare(m, metrics)}
        if not planted[name]["caught_by"]:
            raise UserError(f"tolerances do not catch the planted change {name}: baseline not written")
    baseline = {
        "description": "excess-torque regression: one short deterministic closed-loop run (tests/test_regression.py)",
        "generated_by": "torobo-sim baseline", "version": __version__,
        "run": dict(RUN_SPEC, model_sha256=sha256_file(model)),
        "metrics": metrics, "tolerances": TOLERANCES, "planted": planted,
    }
    write_json(out, baseline)
    print(f"{out}: baseline from {RUN_SPEC['steps']} steps of {RUN_SPEC['task']} in {time.perf_counter() - t0:.0f} s "
          f"(3 runs); excess torque high {metrics['excess_torque_high']}, low {metrics['excess_torque_low']}, "
          f"switches {metrics['switches']}")
    for name, p in planted.items():
        print(f"  planted {name}: caught by {len(p['caught_by'])} metric(s): " + "; ".join(p["caught_by"]))
    return 0
