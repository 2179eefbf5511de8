"""``torobo-sim sweep SPEC.toml --out DIR [--address ADDR] [--max-parallel N]``."""

HELP = 'run a grid of tasks x models x policies x seeds x --set values on Ray (resumable)'  # the one line `torobo-sim --help` shows


def configure(p):
    p.add_argument("spec", metavar="SPEC.toml", help="the sweep's spec (docs/sweeps.md)")
    p.add_argument("--out", required=True, metavar="DIR", help="folder of the logs and index.parquet "
                   "(created; runs whose finished log is there are skipped)")
    p.add_argument("--address", help="attach to this Ray cluster (default: RAY_ADDRESS, else a local Ray)")
    p.add_argument("--max-parallel", type=int, metavar="N",
                   help="runs at once (default: the cluster's CPUs; a local Ray gets N CPUs)")
    p.add_argument("--force", action="store_true", help="run every run again, replacing its log")


def run(args):
    from torobo_sim.errors import UserError
    from torobo_sim.runner.sweep_spec import check_spec, read_spec

    spec = read_spec(args.spec)
    check_spec(spec, args.spec)  # a plain mistake is one line before torch, scipy and Ray are imported
    if args.max_parallel is not None and args.max_parallel < 1:
        raise UserError(f"--max-parallel {args.max_parallel}: expected a positive number of runs at once")
    from torobo_sim.runner.sweep import report, run_sweep

    plan, outcomes = run_sweep(spec, args.out, where=args.spec, address=args.address,
                               max_parallel=args.max_parallel, force=args.force)
    return report(plan, outcomes)
