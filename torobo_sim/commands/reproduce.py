"""``torobo-sim reproduce RUNS_DIR``: analysis/REPRODUCTION.md (signature tables, adaptive
against fixed, figures in analysis/figures/) from the full experiment logs."""

from pathlib import Path

HELP = 'write analysis/REPRODUCTION.md from the full experiments'  # the one line `torobo-sim --help` shows


def configure(p):
    from torobo_sim import paths

    p.add_argument("runs_dir", metavar="RUNS_DIR", help="folder of the experiments' MCAP logs (searched recursively)")
    p.add_argument("--out", default=str(paths.ANALYSIS_DIR), metavar="DIR",
                   help="where REPRODUCTION.md, reproduction_metrics.json and figures/ go (default: analysis/)")
    p.add_argument("--force", action="store_true", help="overwrite an existing REPRODUCTION.md")
    p.add_argument("--allow-incomplete", action="store_true",
                   help="write it even if the set lacks some of the 4 models x 3 tasks x 3 policies (the gaps are stated)")


def run(args):
    import time

    from torobo_sim.analysis import pipeline, reproduction
    from torobo_sim.analysis.output import check_out_dir, prepare_out_dir
    from torobo_sim.env.task import task_names
    from torobo_sim.fileio import write_json, write_text
    from torobo_sim.errors import UserError

    names = ("REPRODUCTION.md", "reproduction_metrics.json")
    check_out_dir(Path(args.out), names, args.force)  # before the work; the folder is made after it
    t0 = time.perf_counter()
    runs = pipeline.read_logs([args.runs_dir])
    gaps = reproduction.completeness(runs, tasks=task_names())  # the design: every task file
    if gaps and not args.allow_incomplete:
        raise UserError(f"{args.runs_dir}: incomplete experiment set ({'; '.join(gaps[:3])}"
                        f"{'; ...' if len(gaps) > 3 else ''}); use --allow-incomplete to report it anyway")
    result, panels = pipeline.compute(runs)
    out = prepare_out_dir(Path(args.out), names, args.force)
    result["generated_by"] = "torobo-sim reproduce"
    result["figures"] = pipeline.draw(runs, result, panels, out / "figures")
    write_json(out / "reproduction_metrics.json", result)
    write_text(out / "REPRODUCTION.md", reproduction.render(result, args.runs_dir, gaps, runs))
    print(f"{out / 'REPRODUCTION.md'}: {len(runs)} logs in {time.perf_counter() - t0:.1f} s; figures in {out / 'figures'}")
    return 0
