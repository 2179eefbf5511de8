"""``torobo-sim baseline``: regenerate analysis/baseline.json on purpose: rerun the short
deterministic regression run, measure it, and check that the tolerances still catch the
two planted changes (human stiffness x2, controller gains x0.5) before writing
(``torobo_sim.runner.baseline``)."""

from __future__ import annotations

HELP = 'regenerate the excess-torque regression baseline'  # the one line `torobo-sim --help` shows


def configure(p):
    from torobo_sim import paths

    p.add_argument("--out", default=str(paths.ANALYSIS_DIR / "baseline.json"), metavar="FILE",
                   help="baseline file (default: analysis/baseline.json)")
    p.add_argument("--model", help="checkpoint (default: models/<the regression run's model>)")
    p.add_argument("--force", action="store_true", help="overwrite an existing baseline")


def run(args):
    import time

    from torobo_sim.fileio import check_output_path, write_json
    from torobo_sim.runner.baseline import make_baseline, model_path, regression_spec

    RUN_SPEC = regression_spec()
    out = check_output_path(args.out, args.force)
    model = model_path(RUN_SPEC, args.model)
    t0 = time.perf_counter()
    baseline = make_baseline(RUN_SPEC, model)
    write_json(out, baseline)
    metrics = baseline["metrics"]
    print(f"{out}: baseline from {RUN_SPEC['steps']} steps of {RUN_SPEC['task']} in {time.perf_counter() - t0:.0f} s "
          f"(3 runs); excess torque high {metrics['excess_torque_high']}, low {metrics['excess_torque_low']}, "
          f"switches {metrics['switches']}")
    for name, p in baseline["planted"].items():
        print(f"  planted {name}: caught by {len(p['caught_by'])} metric(s): " + "; ".join(p["caught_by"]))
    return 0
