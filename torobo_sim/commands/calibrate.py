"""``torobo-sim calibrate TASK [--part human|regulation] [--models GLOB] [--seeds S,...]``:
the calibration rules of ``torobo_sim.runner.calibration`` on preliminary runs. The result goes
to the ``--out`` folder (the details, the E_r figure, and a copy of each task file with the
values and their provenance set); the task files themselves are rewritten only with
``--write-task`` (and ``--force`` where their tables differ from the new values)."""

HELP = 'calibrate the human and the regulation thresholds of a task, by rule'  # the one line `torobo-sim --help` shows


def configure(p):
    p.add_argument("task", help="task name (task1, task2, task3) or a task .toml file (it is rewritten)")
    p.add_argument("--part", choices=("human", "regulation"), default="regulation",
                   help="what to calibrate (default: regulation)")
    p.add_argument("--also", default="", help="human part: further task files that get the same [human] values")
    p.add_argument("--models", help="checkpoint glob (default: models/<task data>_seed*.pt, all four)")
    p.add_argument("--seeds", default=None, help="calibration run seeds (default: 100; never 0, 1, 2)")
    p.add_argument("--steps", type=int, help="preliminary run length (default: 1200 for tasks 1-2, the whole task 3)")
    p.add_argument("--work", help="folder of the preliminary logs (default: runs/calibrate/<task>); finished logs are reused")
    p.add_argument("--jobs", type=int, help="runs at once (default: all cores; each run is a Ray task)")
    p.add_argument("--out", help="folder of the result: details JSON, figure, calibrated copies of the task files "
                                 "(default: runs/calibrate/<task>/result)")
    p.add_argument("--write-task", action="store_true",
                   help="also write the values into the task files themselves (needs --force where they differ)")
    p.add_argument("--force", action="store_true",
                   help="overwrite the result in --out; with --write-task, task files whose tables differ")


def run(args):
    from torobo_sim.commands.run import parse_seeds
    from torobo_sim.env.protocol import load_protocol
    from torobo_sim.errors import UserError
    from torobo_sim.runner import calibration as cal
    from torobo_sim.runner.closed_loop import resolve_task
    from torobo_sim.runner.experiment import find_models
    from torobo_sim.runner.sweep import ray_session

    task_file = resolve_task(args.task)
    protocol = load_protocol(task_file)
    models = find_models(protocol, args.models)
    seeds = parse_seeds(args.seeds, cal.CAL_SEEDS)
    if args.steps is not None and args.steps <= 0:
        raise UserError(f"--steps {args.steps}: must be positive")
    also = [resolve_task(t) for t in args.also.split(",") if t.strip()]
    out = cal.prepare_result_dir(args.out, protocol.name, args.part, [task_file] + also, args.force)
    args.result_dir = out
    c = cal.Calibration(task_file, models, seeds=seeds, steps=args.steps, work=args.work, jobs=args.jobs)
    with ray_session(num_cpus=args.jobs):  # one local Ray for every stage's runs
        return _calibrate(args, c, cal, protocol, task_file, also)


def _calibrate(args, c, cal, protocol, task_file, also):
    from torobo_sim.env.protocol import load_protocol

    if args.part == "human":
        result = c.calibrate_human()
        details = cal.write_details(f"{protocol.name}_human", result, args.result_dir)
        for row in result["tried"]:
            print(f"K_I = {row['integral_gain']:>7g}: mean share {row['share_mean']:.3f} "
                  f"(per run {', '.join(f'{x:.3f}' for x in row['share_per_run'])}), "
                  f"max force {max(row['max_force_per_run']):.1f} N")
        if not result["accepted"]:
            print(f"no effort gain in the grid reaches a mean share of {cal.SHARE_TARGET}; task files unchanged "
                  f"(details: {details})")
            return 1
        prov = c.provenance("human", result)
        prov["share_mean"] = result["tried"][-1]["share_mean"]
        prov["details"] = details.name  # in the result folder (--out)
        sections = {}
        for f in [task_file] + also:
            human = dict(load_protocol(f).human)
            human.update(result["human"])
            sections[f] = {"human": human, "calibration.human": prov}
        return cal.write_result(sections, args.result_dir, args.write_task, args.force)
    result = c.calibrate_regulation()
    high, low = result.pop("samples")
    details = cal.write_details(f"{protocol.name}_regulation", result, args.result_dir)
    figure = cal.er_figure(protocol.name, high, low, result["regulation"], args.result_dir)
    for row in result["tried"]:
        runs = row.get("runs", [])
        dwell = ", ".join(f"{r['median_dwell_high']}/{r['median_dwell_low']}/{r['bounce_fraction'] if r['bounce_fraction'] is None else round(r['bounce_fraction'], 2)}"
                          for r in runs)
        print(f"stage {row['stage']} ({row['er_signal']}, min_dwell {row['min_dwell']}) q=({row['q_high']}, {row['q_low']}) "
              f"{row['set']}: {'accepted' if row.get('passes') else 'rejected'}  [dwell hi/lo/bounce per run: {dwell}]")
    if not result["accepted"]:
        print(f"no parameter set meets the criteria; {task_file} unchanged (details: {details}, figure: {figure})")
        return 1
    reg = {**protocol.regulation, **result["regulation"]}
    prov = c.provenance("regulation", result)
    prov["figure"], prov["details"] = figure.name, details.name  # in the result folder (--out)
    accepted = [r for r in result["tried"] if r.get("passes")][0]
    prov.update(stage=accepted["stage"], q_high=accepted["q_high"], q_low=accepted["q_low"],
                median_dwell_high=[r["median_dwell_high"] for r in accepted["runs"]],
                median_dwell_low=[r["median_dwell_low"] for r in accepted["runs"]],
                bounce_fraction=[round(r["bounce_fraction"], 4) for r in accepted["runs"]])
    print(f"[regulation] {result['regulation']} (figure {figure})")
    return cal.write_result({task_file: {"regulation": reg, "calibration.regulation": prov}}, args.result_dir,
                            args.write_task, args.force)
