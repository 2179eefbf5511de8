"""``torobo-sim interact TASK --model M --out RUN.mcap``: MuJoCo's viewer, in which the person
at the screen is the human (double-click an arm link, Ctrl + right-drag to pull it); the
PV-RNN, its error regression and the regulator run live, w, E_r and the excess torque are
drawn over the view, and the session is logged like a run (docs/viewing.md)."""

HELP = "be the human: pull the robot's arms in MuJoCo's viewer, the PV-RNN live, logged"  # the one line `torobo-sim --help` shows


def configure(p):
    from torobo_sim.commands._args import add_set_argument, add_task_argument
    from torobo_sim.policies import POLICIES

    add_task_argument(p, ": its network, regulation, ER and sensor settings")
    p.add_argument("--model", required=True, help="PV-RNN checkpoint (.pt)")
    p.add_argument("--out", required=True, metavar="RUN.mcap", help="the session's MCAP log")
    p.add_argument("--force", action="store_true", help="overwrite --out")
    p.add_argument("--policy", default="adaptive", choices=POLICIES, help="meta-prior policy")
    p.add_argument("--seed", type=int, default=0, help="seed of the regulator and the inference")
    p.add_argument("--steps", type=int, help="end after this many network steps (default: when the viewer closes)")
    p.add_argument("--max-force", type=float, metavar="N",
                   help="cap on the mouse's pull (default: the task's human max_force)")
    p.add_argument("--scripted-hand", action="store_true",
                   help="keep the scripted human as a second hand, on the task's schedule")
    add_set_argument(p)


def run(args):
    from torobo_sim.commands._args import episode_inputs, parse_overrides
    from torobo_sim.fileio import refuse_same
    from torobo_sim.runner.interact import run_interactive

    refuse_same(args.out, *episode_inputs(args))

    print("torobo-sim interact: double-click an arm link to select it, Ctrl + right-drag to pull it; "
          "close the window to end", flush=True)
    res = run_interactive(args.task, args.model, args.out, policy=args.policy, seed=args.seed, steps=args.steps,
                          force=args.force, scripted_hand=args.scripted_hand, max_force=args.max_force,
                          overrides=parse_overrides(args.set))
    print(f"{res.steps} steps ({res.ended}) in {res.wall_s:.1f} s, {res.switches} meta-prior switches -> {res.path}")
    return 0
