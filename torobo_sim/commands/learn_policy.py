"""``torobo-sim learn-policy TASK --lambda L --budget N --out policies/NAME.json``: a regulation
policy learned by CMA-ES on training episodes (``torobo_sim.runner.learn_policy``,
docs/learned_policy.md); resumes from ``NAME.json.ckpt``."""

HELP = "learn a regulation policy (CMA-ES on the meta-prior environment, episodes on Ray)"


def configure(p):
    from torobo_sim.runner import learn_policy as lp

    from torobo_sim.commands._args import add_task_argument

    add_task_argument(p, " with free-generation phases")
    weight = p.add_mutually_exclusive_group(required=True)
    weight.add_argument("--lambda", dest="lam", type=float, help="lambda of J = C + lambda * L_A (N*m per unit loss)")
    weight.add_argument("--lambda-scale", type=float,
                        help="lambda = K * C0 / L_A0 of the starting point on the training episodes "
                             f"(the documented front: K in {', '.join(f'{k:g}' for k in lp.LAMBDA_SCALES)})")
    p.add_argument("--budget", type=int, required=True, help="candidate evaluations, the starting point included")
    p.add_argument("--out", required=True, help="the policy file to write (JSON)")
    p.add_argument("--models", help="checkpoint glob (default: models/<task data>_seed*.pt, all four)")
    p.add_argument("--train-seeds", default=None,
                   help=f"training run seeds (default: {','.join(map(str, lp.TRAIN_SEEDS))}; never 0, 1, 2 or 100)")
    p.add_argument("--steps", type=int, default=lp.TRAIN_STEPS, help=f"training episode length (default {lp.TRAIN_STEPS})")
    p.add_argument("--popsize", type=int, default=lp.POPSIZE, help=f"CMA-ES population per generation (default {lp.POPSIZE})")
    p.add_argument("--seed", type=int, default=0, help="CMA-ES's seed (recorded in the policy file)")
    p.add_argument("--address", default=None, help="Ray cluster to attach to (default: RAY_ADDRESS, else a new local Ray)")
    p.add_argument("--max-parallel", type=int, default=None, help="CPUs of the local Ray (default: all)")
    p.add_argument("--force", action="store_true", help="overwrite the policy file")


def run(args):
    from torobo_sim.commands._args import parse_seeds
    from torobo_sim.errors import UserError
    from torobo_sim.runner import learn_policy as lp

    if args.max_parallel is not None and args.max_parallel < 1:
        raise UserError(f"--max-parallel {args.max_parallel}: expected a positive number of CPUs")

    out, doc = lp.learn_policy(args.task, out=args.out, models=args.models,
                               train_seeds=parse_seeds(args.train_seeds, lp.TRAIN_SEEDS), steps=args.steps,
                               budget=args.budget, popsize=args.popsize, seed=args.seed, lam=args.lam,
                               lambda_scale=args.lambda_scale, address=args.address, max_parallel=args.max_parallel,
                               force=args.force)
    print(f"{out}: lambda {doc['lambda']:.4g}; best J {doc['best']['objective']:.4g} "
          f"(C {doc['best']['conflict']:.4g} N*m, L_A {doc['best']['autonomy_loss']:.4g}) against the start's "
          f"J {doc['start']['objective']:.4g} (C {doc['start']['conflict']:.4g}, L_A {doc['start']['autonomy_loss']:.4g})")
    return 0
