"""The ``provenance`` metadata record of a log: which code made it, and when.

Written by ``logs.writer.RunLogWriter`` for every log (runs, sweeps, interact, synthetic
logs), beside the ``run`` record, which it leaves unchanged:

- ``git_commit``, ``git_dirty``: the checkout's HEAD and whether it had uncommitted changes
  (``git -C paths.ROOT``; ``"not a git checkout"`` and ``"unknown"`` where git or the
  repository is missing; never an error), and ``git_dirty_paths``: which tracked files had
  them (so that a reader can tell a changed doc from changed code);
- ``package_version`` and the versions of mujoco, dm_control, torch, numba and numpy
  (``importlib.metadata``: read from the installed distributions, none of them imported);
- ``created_utc`` (ISO 8601) and ``time_offset_ns``: the creation time in integer
  nanoseconds since the Unix epoch, added to every message's log/publish time and header
  stamp, so a viewer shows a real date while the times stay the simulated clock
  (``sim_time_ns = stamp_ns - time_offset_ns``, what ``logs.reader`` returns);
- ``numerics_version`` (``torobo_sim.numerics``).

No torch, no mujoco.
"""

from __future__ import annotations

import functools
import subprocess
import time
from datetime import datetime, timezone
from importlib import metadata as importlib_metadata

from torobo_sim import __version__, paths
from torobo_sim.logs import schema
from torobo_sim.numerics import NUMERICS_VERSION

NOT_A_CHECKOUT = "not a git checkout"
UNKNOWN = "unknown"
GIT_TIMEOUT_S = 2.0
MAX_DIRTY_PATHS = 20
DEPENDENCIES = ("mujoco", "dm_control", "torch", "numba", "numpy")
PROVENANCE_FIELDS = {
    "git_commit": "the checkout's HEAD commit, or 'not a git checkout'",
    "git_dirty": "'true' / 'false': uncommitted changes in the checkout ('unknown' without git)",
    "git_dirty_paths": "the tracked files with uncommitted changes, comma-separated (at most "
                       f"{MAX_DIRTY_PATHS}, then '+N more'; empty when clean)",
    "package_version": "torobo_sim's version",
    **{f"{d}_version": f"the installed {d}'s version ('not installed' if absent)" for d in DEPENDENCIES},
    "created_utc": "when the log was created (UTC, ISO 8601)",
    "time_offset_ns": "added to every message time and stamp: the creation time in ns since the epoch",
    "numerics_version": "torobo_sim.numerics.NUMERICS_VERSION of the code that made the log",
}


def _git(*args) -> str | None:
    """``git -C ROOT ARGS`` stdout, or None if git is missing, slow or fails."""
    try:
        res = subprocess.run(["git", "-C", str(paths.ROOT), *args], capture_output=True, text=True,
                             timeout=GIT_TIMEOUT_S, check=False)
    except (OSError, subprocess.SubprocessError):
        return None
    return res.stdout if res.returncode == 0 else None


@functools.lru_cache(maxsize=1)
def git_state() -> tuple[str, str, str]:
    """(commit, dirty, dirty paths): HEAD, 'true'/'false' and the changed tracked files
    (``MAX_DIRTY_PATHS`` at most), or ('not a git checkout', 'unknown', ''). Read once per
    process: the code a process runs is the code it imported, whatever the checkout does after
    (and a sweep worker writing many logs asks git once)."""
    head = _git("rev-parse", "HEAD")
    if not head or not head.strip():
        return NOT_A_CHECKOUT, UNKNOWN, ""
    status = _git("status", "--porcelain", "--untracked-files=no")
    if status is None:
        return head.strip(), UNKNOWN, ""
    changed = [line[3:].strip() for line in status.splitlines() if line.strip()]
    shown = changed[:MAX_DIRTY_PATHS] + ([f"+{len(changed) - MAX_DIRTY_PATHS} more"] if len(changed) > MAX_DIRTY_PATHS else [])
    return head.strip(), "true" if changed else "false", ",".join(shown)


@functools.lru_cache(maxsize=1)
def _versions() -> tuple:
    return tuple(_version(name) for name in DEPENDENCIES)


def dependency_versions() -> dict:
    """name -> installed version of each of ``DEPENDENCIES`` (none imported; read once per process)."""
    return dict(zip(DEPENDENCIES, _versions()))


def _version(name: str) -> str:
    try:
        return importlib_metadata.version(name)
    except importlib_metadata.PackageNotFoundError:
        return "not installed"


def provenance_record(created_ns: int | None = None, numerics_version: int = NUMERICS_VERSION) -> dict:
    """The ``provenance`` record (text values, ``PROVENANCE_FIELDS``), created now unless
    ``created_ns`` (ns since the epoch) is given."""
    created_ns = time.time_ns() if created_ns is None else int(created_ns)
    commit, dirty, dirty_paths = git_state()
    created = datetime.fromtimestamp(created_ns // 1_000_000_000, tz=timezone.utc)
    record = {"git_commit": commit, "git_dirty": dirty, "git_dirty_paths": dirty_paths, "package_version": __version__}
    record.update({f"{k}_version": v for k, v in dependency_versions().items()})
    record.update(created_utc=created.strftime("%Y-%m-%dT%H:%M:%S") + f".{created_ns % 1_000_000_000:09d}Z",
                  time_offset_ns=str(created_ns), numerics_version=str(int(numerics_version)))
    return record


def time_offset_ns(metadata: dict) -> int:
    """The offset of a log's message times (0 for a log written before provenance)."""
    value = (metadata.get(schema.PROVENANCE_METADATA) or {}).get("time_offset_ns", "0")
    try:
        return int(value)
    except (TypeError, ValueError):
        return 0


def numerics_version(metadata: dict) -> str:
    """A log's numerics version as text, or 'unknown' (a log without a provenance record)."""
    value = (metadata.get(schema.PROVENANCE_METADATA) or {}).get("numerics_version")
    return str(value) if value not in (None, "") else UNKNOWN
