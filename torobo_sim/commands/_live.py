"""The ``--live`` options that ``run`` and ``demo`` share, and the sinks they ask for."""

from __future__ import annotations

DEFAULT_WAIT_S = 60.0
MAX_WAIT_S = 3600.0  # the longest --wait for a Foxglove client (an hour; inf is refused)


def add_live_arguments(p) -> None:
    from torobo_sim.live.foxglove_sink import DEFAULT_PORT
    from torobo_sim.live.rerun_sink import DEFAULT_CONNECT, DEFAULT_WEB_PORT

    g = p.add_argument_group("live view (docs/viewing.md)")
    g.add_argument("--live", action="store_true",
                   help="stream the run while it goes: to a rerun viewer it starts (needs a display), "
                        "or as --connect, --web or --foxglove say")
    where = g.add_mutually_exclusive_group()
    where.add_argument("--connect", metavar="ADDR", nargs="?", const=DEFAULT_CONNECT,
                       help=f"with --live: to a running rerun viewer (default {DEFAULT_CONNECT})")
    where.add_argument("--web", metavar="PORT", nargs="?", type=int, const=DEFAULT_WEB_PORT,
                       help=f"with --live: serve a rerun web viewer on 127.0.0.1:PORT (default {DEFAULT_WEB_PORT})")
    where.add_argument("--foxglove", action="store_true",
                       help="with --live: serve the log's channels on a Foxglove WebSocket on 127.0.0.1")
    g.add_argument("--foxglove-port", type=int, default=DEFAULT_PORT, metavar="N",
                   help=f"with --foxglove: the port (default {DEFAULT_PORT}; 0: any free port)")
    g.add_argument("--wait", type=float, nargs="?", const=DEFAULT_WAIT_S, metavar="SECONDS",
                   help=f"with --foxglove: start the run only once a client subscribes "
                        f"(give up after SECONDS, default {DEFAULT_WAIT_S:g})")


def live_sinks(args) -> list:
    """The live sinks ``args`` ask for ([] without --live); every option checked first."""
    from torobo_sim.errors import UserError

    if not args.live:
        for name, given in (("--connect", args.connect is not None), ("--web", args.web is not None),
                            ("--foxglove", args.foxglove), ("--wait", args.wait is not None)):
            if given:
                raise UserError(f"{name} is an option of --live: add --live")
        return []
    if args.wait is not None and not args.foxglove:
        raise UserError("--wait waits for a Foxglove client: it needs --foxglove")
    if args.wait is not None and not 0 < args.wait <= MAX_WAIT_S:
        raise UserError(f"--wait {args.wait:g}: must be a positive number of seconds, at most {MAX_WAIT_S:g}")
    announce = _announce
    if args.foxglove:
        from torobo_sim.live.foxglove_sink import FoxgloveSink

        return [FoxgloveSink(port=args.foxglove_port, wait=args.wait, announce=announce)]
    from torobo_sim.live.rerun_sink import RerunSink

    if args.connect is not None:
        return [RerunSink("connect", address=args.connect, announce=announce)]
    if args.web is not None:
        if not 1 <= args.web <= 65535:
            raise UserError(f"--web {args.web}: expected a port 1..65535")
        return [RerunSink("web", web_port=args.web, announce=announce)]
    return [RerunSink("spawn", announce=announce)]


def _announce(line: str) -> None:
    print(line, flush=True)
