"""``torobo-sim study NAME [--address ADDR] [--out DIR]``: run a study of studies/ on the sweep
engine (resumable) and write its generated block and figure into the docs
(``torobo_sim.runner.study``)."""

HELP = "run a study of studies/ (a sweep spec + what to compute) and write its generated doc block (resumable)"


def configure(p):
    import argparse

    from torobo_sim.runner.study import help_lines, studies_dir

    p.formatter_class = argparse.RawDescriptionHelpFormatter
    p.epilog = f"studies ({studies_dir()}):\n" + "\n".join(f"  {line}" for line in help_lines()) if help_lines() \
        else f"no studies in {studies_dir()}"
    p.add_argument("name", metavar="NAME", help="the study (a file NAME.toml of studies/, or its path)")
    p.add_argument("--out", metavar="DIR", help="folder of the study's logs (default: runs/studies/NAME; "
                   "runs whose finished log is there are not run again)")
    p.add_argument("--address", help="attach to this Ray cluster (default: RAY_ADDRESS, else a local Ray)")
    p.add_argument("--max-parallel", type=int, metavar="N", help="runs at once (default: the cluster's CPUs); also "
                   "the conditions analysed at once, on this machine (default: its CPUs)")


def run(args):
    from torobo_sim.runner.study import run_study

    res = run_study(args.name, out=args.out, address=args.address, max_parallel=args.max_parallel)
    print(f"study {res['study']}: {res['runs']} runs ({res['ran']} run now) in {res['out']}")
    for block in res["blocks"]:
        print(f"  wrote {block}")
    if res["figure"]:
        print(f"  wrote {res['figure']}")
    return 0
