"""``torobo-sim calibrate TASK [--part human|regulation] [--models GLOB] [--seeds S,...]``:
the calibration rules of ``torobo_sim.runner.calibration`` on preliminary runs. The result goes
to the ``--out`` folder (the details, the E_r figure, and a copy of each task file with the
values and their provenance set); the task files themselves are rewritten only with
``--write-task`` (and ``--force`` where their tables differ from the new values)."""

HELP = 'calibrate the human and the regulation thresholds of a task, by rule'  # the one line `torobo-sim --help` shows


def configure(p):
    from torobo_sim.commands._args import add_task_argument

    add_task_argument(p)
    p.add_argument("--part", choices=("human", "regulation"), default="regulation",
                   help="what to calibrate (default: regulation)")
    p.add_argument("--also", default="", help="human part: further task files that get the same [human] values")
    p.add_argument("--models", help="checkpoint glob (default: models/<task data>_seed*.pt, all four)")
    p.add_argument("--seeds", default=None, help="calibration run seeds (default: 100; never 0, 1, 2)")
    p.add_argument("--steps", type=int, help="preliminary run length (default: the task file's calibration_steps, else the whole task)")
    p.add_argument("--work", help="folder of the preliminary logs (default: runs/calibrate/<task>); finished logs are reused")
    p.add_argument("--jobs", type=int, help="runs at once (default: all cores; each run is a Ray task)")
    p.add_argument("--out", help="folder of the result: details JSON, figure, calibrated copies of the task files "
                                 "(default: runs/calibrate/<task>/result)")
    p.add_argument("--write-task", action="store_true",
                   help="also write the values into the task files themselves (needs --force where they differ)")
    p.add_argument("--force", action="store_true",
                   help="overwrite the result in --out; with --write-task, task files whose tables differ")


def run(args):
    from torobo_sim.commands._args import parse_seeds
    from torobo_sim.runner import calibration as cal

    return cal.calibrate(args.task, part=args.part, also=[t for t in args.also.split(",") if t.strip()],
                         models=args.models, seeds=parse_seeds(args.seeds, cal.CAL_SEEDS), steps=args.steps,
                         work=args.work, jobs=args.jobs, out=args.out, write_task=args.write_task, force=args.force,
                         say=print)
