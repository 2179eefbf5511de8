"""``torobo-sim train``: train a PV-RNN on the PFSM or Task 3 data (torobo_sim.pvrnn.train)."""

HELP = 'train a PV-RNN on the PFSM or Task 3 data'  # the one line `torobo-sim --help` shows


def configure(p):
    from torobo_sim.datasets import DATA_KINDS

    p.add_argument("--data", required=True, choices=DATA_KINDS, help="training data (torobo_sim.datasets)")
    p.add_argument("--seed", type=int, required=True, help="weight/A/noise seed")
    p.add_argument("--epochs", type=int, help="number of epochs (default: the schedule's)")
    p.add_argument("--schedule", default="default", choices=("default", "paper"),
                   help="default: stateful truncated BPTT (chunks of 100); paper: full BPTT, 50,000 epochs")
    p.add_argument("--resume", action="store_true", help="continue from runs/train/NAME.state.pt")
    p.add_argument("--out", required=True, help="checkpoint path, e.g. models/pfsm_seed0.pt")
    p.add_argument("--force", action="store_true", help="overwrite an existing checkpoint")
    p.add_argument("--init", metavar="CKPT", help="start from this checkpoint's weights (fine-tuning)")
    p.add_argument("--no-progress", action="store_true", help="no progress bar")


def run(args):
    from torobo_sim.pvrnn.train import train

    card = train(args.data, args.seed, args.out, epochs=args.epochs, schedule=args.schedule,
                 resume=args.resume, force=args.force, progress=not args.no_progress, init=args.init)
    q = card["quality"]
    print(f"{args.out}: F/step {card['final_loss_terms']['loss']:.5f}, recon {card['final_loss_terms']['recon']:.5f}, "
          f"{card['wall_time_s']:.0f} s; free generation: period {q['period']}, counts {q['primitive_counts']}, "
          f"mean TV {q['mean_tv']:.3f}, forbidden {q['forbidden_fraction']:.3f}, passes {q['passes']}")
    return 0
