"""``torobo-sim bench WHICH``: benchmarks, each in ``torobo_sim.bench.<which>``.

Every benchmark prints medians over repeats and ratios measured side by side in one run.
"""

import importlib

HELP = 'benchmarks: sim, pvrnn, loop, analyze, live, sweep, interact, kernel'  # the one line `torobo-sim --help` shows

SUITES = ("sim", "pvrnn", "loop", "analyze", "live", "sweep", "interact", "kernel")
NEEDS_DISPLAY = ("interact",)  # "all" skips these without a display (run under xvfb-run for them)


def configure(p):
    p.add_argument("which", choices=SUITES + ("all",), help="which benchmark to run")
    p.add_argument("--quick", action="store_true", help="fewer repeats, for a smoke check")
    p.add_argument("--json", metavar="FILE", help="also write the figures as JSON")
    p.add_argument("--force", action="store_true", help="overwrite an existing --json file")


def run(args):
    import json

    from torobo_sim.fileio import atomic_write, check_output_path
    from torobo_sim.runner.interact import has_display

    if args.json:
        check_output_path(args.json, args.force)  # before the benchmarks run
    results = {}
    for name in SUITES if args.which == "all" else (args.which,):
        if args.which == "all" and name in NEEDS_DISPLAY and not has_display():
            print(f"== bench {name}: skipped (no display; run it under xvfb-run) ==")
            continue
        print(f"== bench {name} ==")
        results[name] = importlib.import_module(f"torobo_sim.bench.{name}").run(quick=args.quick)
    if args.json:
        with atomic_write(args.json) as f:
            f.write(json.dumps(results, indent=2).encode())
    return 0
