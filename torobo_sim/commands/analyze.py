"""``torobo-sim analyze RUNS... --out DIR``: metrics.json, report.md and figures from MCAP
logs (reads logs only: no MuJoCo, no torch, no re-simulation). ``analyze DIR`` on a sweep
folder (an index.parquet with a grid): the regime effects per grid point and the
sensitivity figures, into DIR/analysis by default."""

HELP = 'statistics, report and figures from MCAP logs'  # the one line `torobo-sim --help` shows


def configure(p):
    from torobo_sim.commands._args import add_allow_mixed

    p.add_argument("runs", nargs="+", metavar="RUNS", help="MCAP run logs, or folders searched for *.mcap")
    p.add_argument("--out", metavar="DIR", help="output folder (created; its parent must exist); "
                   "required but for a sweep folder (default: SWEEP/analysis)")
    p.add_argument("--force", action="store_true", help="overwrite metrics.json/report.md/figures in DIR")
    add_allow_mixed(p)


def run(args):
    from torobo_sim.progress import stage_progress

    with stage_progress("analyze", unit="item") as bar:  # before the imports: they take seconds
        bar("loading the analysis")
        return _run(args, bar)


def _run(args, bar):
    from pathlib import Path

    from torobo_sim.analysis.pipeline import analyze
    from torobo_sim.analysis.sweep import analyze_sweep, sweep_axes
    from torobo_sim.commands._args import allow_mixed_hint
    from torobo_sim.errors import UserError
    from torobo_sim.fileio import refuse_same

    refuse_same(args.out, *args.runs)  # --force replaces the whole folder: never one holding an input
    if len(args.runs) == 1 and Path(args.runs[0]).is_dir() and sweep_axes(args.runs[0]):
        with allow_mixed_hint():
            res = analyze_sweep(args.runs[0], args.out, force=args.force, allow_mixed=args.allow_mixed)
        print(f"sweep over {', '.join(res['axes'])}: {sum(len(e) for p in res['effects'].values() for e in p.values())} "
              f"grid points -> {res['out_dir']}/sweep.json, sweep.md, figures/")
        for line in res["skipped"]:
            print(f"  skipped: {line}")
        return 0
    if args.out is None:
        raise UserError("--out DIR is required (only a sweep folder has a default)")
    with allow_mixed_hint():
        result = analyze(args.runs, args.out, force=args.force, allow_mixed=args.allow_mixed, progress=bar)
    t = result["timing"]
    bar.close()
    print(f"analyzed {t['runs']} logs: read {t['read_s']:.2f} s, statistics+KPCA {t['compute_s']:.2f} s, "
          f"figures {t['figures_s']:.2f} s -> {args.out}/metrics.json, report.md, figures/")
    for task, verdicts in sorted(result["signature"].items()):
        holds = [m for m, v in verdicts.items() if v == "holds"]
        print(f"  {task}: regime effects holding (CI excludes 0, expected sign): {', '.join(holds) or 'none'}")
    for line in result.get("skipped", []):
        print(f"  skipped: {line}")
    return 0
