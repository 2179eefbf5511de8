"""``torobo-sim experiment TASK [--models GLOB] [--policies a,b,c] --out DIR``."""

from torobo_sim.commands._args import add_episode_arguments
from torobo_sim.policies import POLICIES, STUDY_POLICIES

HELP = 'run all models x policies x seeds of a task on Ray (a preset of sweep)'  # the one line `torobo-sim --help` shows


def configure(p):
    add_episode_arguments(p, out_help="output folder for the MCAP logs (the same seed and --set for every run)")
    p.add_argument("--models", help="checkpoint glob (default: models/<task data>_seed*.pt)")
    p.add_argument("--policies", default=",".join(STUDY_POLICIES),
                   help=f"comma-separated, of {', '.join(POLICIES)} (default: {', '.join(STUDY_POLICIES)})")
    p.add_argument("--jobs", type=int, help="runs at once (default: all cores; each run is a Ray task)")
    p.add_argument("--address", help="attach to this Ray cluster (default: RAY_ADDRESS, else a local Ray)")
    p.add_argument("--seeds", help="comma-separated run seeds, each a replicate of every model x policy "
                   "(default: --seed)")


def run(args):
    from torobo_sim.analysis.episode import experiment_table
    from torobo_sim.commands._args import parse_overrides, parse_seeds
    from torobo_sim.runner.experiment import run_experiment
    from torobo_sim.runner.sweep import report

    policies = [p.strip() for p in args.policies.split(",") if p.strip()]
    seeds = parse_seeds(args.seeds, [args.seed])
    plan, outcomes = run_experiment(args.task, args.models, policies, args.out, seeds=seeds, steps=args.steps,
                                    jobs=args.jobs, force=args.force, overrides=parse_overrides(args.set),
                                    address=args.address)
    wall = {o.run.key: o.wall_s for o in outcomes}
    print()
    print(experiment_table([(r.out, r.model.stem, r.policy, r.seed, wall.get(r.key)) for r in plan.runs]))
    print()
    return report(plan, outcomes)
