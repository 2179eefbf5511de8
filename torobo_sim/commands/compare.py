"""``torobo-sim compare RUNS_A RUNS_B``: do two sets of the same runs, made two ways, agree?
(The rule of docs/fast_path.md, ``torobo_sim.analysis.agreement``.)"""

HELP = "check that two sets of the same runs (e.g. float64 and float32 ER) agree on their regime statistics"  # the one line `torobo-sim --help` shows


def configure(p):
    p.add_argument("runs_a", metavar="RUNS_A", help="the reference logs: a folder (searched recursively) or one log")
    p.add_argument("runs_b", metavar="RUNS_B", help="the logs compared with them, paired by task, model, policy and seed")
    p.add_argument("--paired-only", action="store_true",
                   help="leave out the runs without a partner in the other set (default: an error)")
    p.add_argument("--json", metavar="FILE", help="also write the result as JSON to FILE")
    p.add_argument("--force", action="store_true", help="overwrite an existing --json FILE")


def run(args):
    from pathlib import Path

    from torobo_sim.analysis.agreement import Unpaired, agreement, table_lines
    from torobo_sim.analysis.inputs import load_runs
    from torobo_sim.errors import UserError
    from torobo_sim.fileio import check_output_path, refuse_same, write_json

    refuse_same(args.json, args.runs_a, args.runs_b)
    out = None if args.json is None else check_output_path(Path(args.json), args.force)
    try:
        res = agreement(load_runs([args.runs_a], states=False), load_runs([args.runs_b], states=False), args.paired_only)
    except Unpaired as e:
        raise UserError(f"{e} (--paired-only leaves them out)") from None
    if res["agrees"] is None:  # neither "agree" nor "do not agree": the rule needs replicates
        k = res["undecided"][0]
        raise UserError(f"{args.runs_a} vs {args.runs_b}: cannot decide: {len(res['undecided'])} metric(s), e.g. {k}, "
                        f"have {res['metrics'][k]['why']} ({len(res['models'])} paired model(s))")
    res.update(runs_a=args.runs_a, runs_b=args.runs_b)
    print(f"{res['pairs']} paired runs, {len(res['models'])} models (replicates)"
          + (f"; {res['unpaired']} unpaired left out" if res["unpaired"] else ""))
    print("\n".join(table_lines(res)))
    print(f"effect ({res['effect']} CI above 0): A {'yes' if res['effect_in_a'] else 'no'}, "
          f"B {'yes' if res['effect_in_b'] else 'no'}")
    print("the two sets agree" if res["agrees"] else "the two sets do NOT agree (see the rows marked no)")
    if out is not None:
        write_json(out, res)
        print(f"-> {out}")
    return 0 if res["agrees"] else 1
