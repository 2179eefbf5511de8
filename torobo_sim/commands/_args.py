"""Argument parsing shared by several commands: the episode options of ``run``,
``experiment`` and ``interact``, ``--set`` overrides, ``--seeds`` lists, ``--allow-mixed`` of
the commands that pool logs, and the files a run reads (which its output may not be)."""

from __future__ import annotations

import contextlib


def task_help(what: str = "") -> str:
    """The help of a TASK argument, naming the task files there are (``paths.tasks_dir()``)."""
    from torobo_sim import paths

    names = ", ".join(sorted(p.stem for p in paths.tasks_dir().glob("*.toml"))) or "none found"
    return f"task name (a file of tasks/: {names}) or a task .toml file{what}"


def add_task_argument(p, what: str = "") -> None:
    p.add_argument("task", help=task_help(what))


def add_set_argument(p) -> None:
    p.add_argument("--set", action="append", default=[], metavar="SECTION.KEY=VALUE",
                   help="override a task-file value, e.g. human.stiffness=800 or sensor.noise_std=0.05")


def add_episode_arguments(p, out_help: str) -> None:
    """The options ``run`` and ``experiment`` share: task, --seed, --steps, --out, --force, --set."""
    add_task_argument(p)
    p.add_argument("--seed", type=int, default=0, help="run seed (regulator, inference, human, sensors)")
    p.add_argument("--steps", type=int, help="network steps per run (default: the whole task)")
    p.add_argument("--out", required=True, help=out_help)
    p.add_argument("--force", action="store_true", help="overwrite existing logs")
    add_set_argument(p)


def add_allow_mixed(p) -> None:
    """``--allow-mixed`` of the commands that pool logs (``analysis.inputs.check_numerics``)."""
    p.add_argument("--allow-mixed", action="store_true",
                   help="pool logs made under different numerics versions (default: refused)")


@contextlib.contextmanager
def allow_mixed_hint():
    """A pooled set of logs of mixed numerics versions (``analysis.inputs.MixedNumerics``) as the
    user's one-line error, naming the flag that pools them anyway."""
    from torobo_sim.analysis.inputs import MixedNumerics
    from torobo_sim.errors import UserError

    try:
        yield
    except MixedNumerics as e:
        raise UserError(f"{e} (--allow-mixed pools them anyway)") from None


def parse_seeds(text: str | None, default) -> list[int]:
    """``--seeds 0,1,2`` as a list of integers (``default`` when not given)."""
    from torobo_sim.errors import UserError

    if not text:
        return list(default)
    try:
        return [int(s) for s in text.split(",")]
    except ValueError:
        raise UserError(f"--seeds {text!r}: expected comma-separated integers") from None


def parse_overrides(items) -> dict:
    """``--set SECTION.KEY=VALUE`` items as ``{"SECTION.KEY": value}``, each value read as a
    TOML value (a number, a string, true/false), or as text where it is none."""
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
