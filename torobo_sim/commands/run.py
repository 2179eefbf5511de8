"""``torobo-sim run TASK --model CKPT [--policy P] [--seed S] [--steps N] --out RUN.mcap``."""

from torobo_sim.commands._live import add_live_arguments
from torobo_sim.policies import POLICIES

HELP = 'run one model through a task, logged to MCAP'  # the one line `torobo-sim --help` shows


def add_episode_arguments(p, out_help: str) -> None:
    """The options ``run`` and ``experiment`` share: task, --seed, --steps, --out, --force, --set."""
    p.add_argument("task", help="task name (task1, task2, task3) or a task .toml file")
    p.add_argument("--seed", type=int, default=0, help="run seed (regulator, inference, human, sensors)")
    p.add_argument("--steps", type=int, help="network steps per run (default: the whole task)")
    p.add_argument("--out", required=True, help=out_help)
    p.add_argument("--force", action="store_true", help="overwrite existing logs")
    p.add_argument("--set", action="append", default=[], metavar="SECTION.KEY=VALUE",
                   help="override a task-file value, e.g. human.stiffness=800 or sensor.noise_std=0.05")


def configure(p):
    add_episode_arguments(p, out_help="output MCAP log")
    p.add_argument("--model", required=True, help="PV-RNN checkpoint (.pt)")
    p.add_argument("--policy", default="adaptive",
                   help=f"meta-prior policy: {', '.join(POLICIES)}, or learned:PATH (a policy file)")
    add_live_arguments(p)


def parse_seeds(text: str | None, default) -> list[int]:
    """``--seeds 0,1,2`` as a list of integers (``default`` when not given)."""
    from torobo_sim.errors import UserError

    if not text:
        return list(default)
    try:
        return [int(s) for s in text.split(",")]
    except ValueError:
        raise UserError(f"--seeds {text!r}: expected comma-separated integers") from None


def parse_overrides(items):
    import tomllib

    from torobo_sim.errors import UserError

    out = {}
    for item in items:
        key, sep, value = item.partition("=")
        if not sep:
            raise UserError(f"--set {item!r}: expected SECTION.KEY=VALUE")
        try:
            out[key] = tomllib.loads(f"v = {value}")["v"]
        except tomllib.TOMLDecodeError:
            out[key] = value
    return out


def episode_inputs(args) -> list:
    """The files a run reads (a task file, the model, a policy file): its output may be none."""
    from torobo_sim.policies import is_learned, policy_file

    policy = getattr(args, "policy", None)
    return [args.task if str(args.task).endswith(".toml") else None, getattr(args, "model", None),
            policy_file(policy) if policy and is_learned(policy) else None]


def run(args):
    from torobo_sim.commands._live import live_sinks
    from torobo_sim.fileio import refuse_same
    from torobo_sim.runner.progress import step_progress
    from torobo_sim.runner.closed_loop import run_episode

    refuse_same(args.out, *episode_inputs(args))
    live = live_sinks(args)
    with step_progress(f"{args.task} {args.policy}") as progress:
        res = run_episode(args.task, args.model, policy=args.policy, seed=args.seed, steps=args.steps,
                          out_path=args.out, force=args.force, overrides=parse_overrides(args.set),
                          progress=progress, live=live)
    state = "interrupted after" if res.interrupted else "finished"
    print(f"{state} {res.steps} steps in {res.wall_s:.1f} s, {res.switches} meta-prior switches -> {res.path}")
    return 130 if res.interrupted else 0
