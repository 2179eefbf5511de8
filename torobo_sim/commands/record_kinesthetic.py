"""``torobo-sim record-kinesthetic --seed S --steps N --out FILE``: one Task 3 training
recording by kinesthetic teaching (``torobo_sim.runner.kinesthetic``), written as .npz."""

from __future__ import annotations

HELP = 'record one Task 3 kinesthetic-teaching sequence'  # the one line `torobo-sim --help` shows


def configure(p):
    p.add_argument("--seed", type=int, required=True, help="the human's seed")
    p.add_argument("--steps", type=int, required=True, help="network steps (10 Hz) to record")
    p.add_argument("--out", required=True, help=".npz file to write")
    p.add_argument("--force", action="store_true", help="overwrite an existing file")


def run(args):
    from torobo_sim.errors import UserError
    from torobo_sim.fileio import check_output_path
    from torobo_sim.runner.kinesthetic import MAX_STEPS, record, save

    if not 1 <= args.steps <= MAX_STEPS:
        raise UserError(f"--steps {args.steps}: must be 1..{MAX_STEPS:,}")
    out = check_output_path(args.out, args.force)
    arrays, meta = record(args.seed, args.steps)
    save(out, arrays, meta)
    x = arrays["x"]
    print(f"wrote {out}: {args.steps} steps, seed {args.seed}, x range [{x.min():.2f}, {x.max():.2f}], "
          f"mean human force {meta['mean_human_force_N']:.1f} N")
    return 0
