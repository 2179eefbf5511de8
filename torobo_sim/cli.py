"""The ``torobo-sim`` command line.

Each subcommand lives in its own module under ``torobo_sim.commands`` exposing
``configure(parser)`` and ``run(args) -> int | None``; modules are imported only when their
subcommand runs, so ``torobo-sim --help`` stays fast. A ``UserError`` is printed as one line.
"""

from __future__ import annotations

import argparse
import importlib
import sys

from torobo_sim.errors import OutputExists, UserError

COMMANDS = {
    "render": ("render", "render headless: the hold posture to a PNG, or a run log's episode to an MP4"),
    "record-kinesthetic": ("record_kinesthetic", "record one Task 3 kinesthetic-teaching sequence"),
    "train": ("train", "train a PV-RNN on the PFSM or Task 3 data"),
    "run": ("run", "run one model through a task, logged to MCAP"),
    "experiment": ("experiment", "run all models x policies of a task in parallel"),
    "calibrate": ("calibrate", "calibrate the human and the regulation thresholds of a task, by rule"),
    "demo": ("demo", "the main job: a short Task 1 run with a shipped model, summary and figure"),
    "analyze": ("analyze", "statistics, report and figures from MCAP logs"),
    "replay": ("replay", "turn an MCAP log into a rerun recording"),
    "interact": ("interact", "be the human: pull the robot's arms in MuJoCo's viewer, the PV-RNN live, logged"),
    "baseline": ("baseline", "regenerate the excess-torque regression baseline"),
    "reproduce": ("reproduce", "write analysis/REPRODUCTION.md from the full experiments"),
    "bench": ("bench", "benchmarks: sim, pvrnn, loop, analyze, live"),
}


def build_parser(load: str | None = None) -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="torobo-sim", description=__doc__.splitlines()[0])
    parser.add_argument("--version", action="version", version=_version())
    sub = parser.add_subparsers(dest="command", required=True, metavar="COMMAND")
    for name, (module, help_) in COMMANDS.items():
        p = sub.add_parser(name, help=help_, description=help_)
        if name == load:
            importlib.import_module(f"torobo_sim.commands.{module}").configure(p)
        else:
            p.add_argument("rest", nargs=argparse.REMAINDER, help=argparse.SUPPRESS)
    return parser


def _version() -> str:
    from torobo_sim import __version__

    return f"torobo-sim {__version__}"


def main(argv: list[str] | None = None) -> int:
    argv = sys.argv[1:] if argv is None else list(argv)
    command = next((a for a in argv if not a.startswith("-")), None)
    parser = build_parser(load=command if command in COMMANDS else None)
    args = parser.parse_args(argv)
    module = importlib.import_module(f"torobo_sim.commands.{COMMANDS[args.command][0]}")
    try:
        return int(module.run(args) or 0)
    except UserError as e:
        hint = " (use --force to overwrite)" if isinstance(e, OutputExists) else ""
        print(f"torobo-sim {args.command}: error: {e}{hint}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print(f"torobo-sim {args.command}: interrupted", file=sys.stderr)
        return 130


if __name__ == "__main__":
    sys.exit(main())
