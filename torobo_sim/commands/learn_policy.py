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
    p.add_argument("--popsize", type=int, default=6, help="CMA-ES population per generation (default 6)")
    p.add_argument("--seed", type=int, default=0, help="CMA-ES's seed (recorded in the policy file)")
    p.add_argument("--address", default=None, help="Ray cluster to attach to (default: RAY_ADDRESS, else a new local Ray)")
    p.add_argument("--max-parallel", type=int, default=None, help="CPUs of the local Ray (default: all)")
    p.add_argument("--force", action="store_true", help="overwrite the policy file")


def run(args):
    from pathlib import Path

    from tqdm import tqdm

    from torobo_sim.commands._args import parse_seeds
    from torobo_sim.env.task import load_task, resolve_task
    from torobo_sim.errors import UserError
    from torobo_sim.fileio import check_output_path, refuse_same
    from torobo_sim.runner import learn_policy as lp
    from torobo_sim.runner.experiment import find_models

    out = check_output_path(Path(args.out), args.force)
    protocol = load_task(args.task)
    models = find_models(protocol, args.models)
    seeds = parse_seeds(args.train_seeds, lp.TRAIN_SEEDS)
    refuse_same(out, resolve_task(args.task), *models)
    if args.max_parallel is not None and args.max_parallel < 1:
        raise UserError(f"--max-parallel {args.max_parallel}: expected a positive number of CPUs")
    cfg, base = lp.search_config(args.task, models, seeds, args.steps, args.budget, args.popsize, args.seed,
                                 args.lam, args.lambda_scale)
    search = lp.PolicySearch(cfg, base, Path(f"{out}.ckpt"), None)
    search.load()  # a damaged or foreign checkpoint is refused before Ray starts
    evaluate, started = lp.ray_evaluator(str(resolve_task(args.task)), models, seeds, cfg.steps,
                                         address=args.address, num_cpus=args.max_parallel)
    search.evaluate = evaluate
    try:
        with tqdm(total=cfg.budget, desc="candidates", unit="cand") as bar:
            search.run(progress=bar)
    finally:
        if started:
            import ray

            ray.shutdown()
    lp.write_policy(search, out, force=args.force)
    doc = search.policy_document()["provenance"]
    print(f"{out}: lambda {doc['lambda']:.4g}; best J {doc['best']['objective']:.4g} "
          f"(C {doc['best']['conflict']:.4g} N*m, L_A {doc['best']['autonomy_loss']:.4g}) against the start's "
          f"J {doc['start']['objective']:.4g} (C {doc['start']['conflict']:.4g}, L_A {doc['start']['autonomy_loss']:.4g})")
    return 0
