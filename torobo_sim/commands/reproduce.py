"""``torobo-sim reproduce RUNS_DIR``: analysis/REPRODUCTION.md (signature tables, adaptive
against fixed, figures in analysis/figures/) from the full experiment logs."""

HELP = 'write analysis/REPRODUCTION.md from the full experiments'  # the one line `torobo-sim --help` shows


def configure(p):
    from torobo_sim import paths
    from torobo_sim.commands._args import add_allow_mixed

    p.add_argument("runs_dir", metavar="RUNS_DIR", help="folder of the experiments' MCAP logs (searched recursively)")
    p.add_argument("--out", default=str(paths.ANALYSIS_DIR), metavar="DIR",
                   help="where REPRODUCTION.md, reproduction_metrics.json and figures/ go (default: analysis/)")
    p.add_argument("--force", action="store_true", help="overwrite an existing REPRODUCTION.md")
    p.add_argument("--allow-incomplete", action="store_true",
                   help="write it even if the set lacks some of the design's runs (the full study's tasks, "
                   "4 models, 3 policies; the gaps are stated)")
    add_allow_mixed(p)


def run(args):
    from torobo_sim.progress import stage_progress

    with stage_progress("reproduce", unit="item") as bar:  # before the imports: they take seconds
        bar("loading the analysis")
        return _run(args, bar)


def _run(args, bar):
    from torobo_sim.analysis.reproduction import IncompleteSet, reproduce
    from torobo_sim.commands._args import allow_mixed_hint
    from torobo_sim.errors import UserError
    from torobo_sim.runner.study import design_tasks

    study_tasks = design_tasks() or ()  # the full study's tasks (studies/full.toml): a set of any of them needs all
    try:
        with allow_mixed_hint():
            result = reproduce(args.runs_dir, args.out, force=args.force, allow_incomplete=args.allow_incomplete,
                               study_tasks=study_tasks, allow_mixed=args.allow_mixed, progress=bar)
    except IncompleteSet as e:
        raise UserError(f"{e}; use --allow-incomplete to report it anyway") from None
    bar.close()
    out, t = result["out"], result["timing"]
    seconds = t["read_s"] + t["compute_s"] + t["figures_s"] + t["write_s"]
    print(f"{out / 'REPRODUCTION.md'}: {t['runs']} logs in {seconds:.1f} s; figures in {out / 'figures'}")
    return 0
