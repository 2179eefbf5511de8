"""Run logs exported to the formats robot-learning tools load (``torobo-sim export``):

- ``lerobot.py``: a LeRobot dataset (v2.1 layout: a Parquet file and an MP4 per episode,
  ``meta/info.json``, ``episodes.jsonl``, ``tasks.jsonl``, ``episodes_stats.jsonl``);
- ``ros2.py``: one MCAP per run with ROS 2 message encodings (CDR; sensor_msgs/JointState,
  geometry_msgs/WrenchStamped, tf2_msgs/TFMessage), as ``ros2 bag`` writes them.

``export_runs(runs, fmt, out, force)`` takes log files or folders of logs and writes the
folder ``out`` whole: built in a temp folder beside it and renamed when complete (an existing
``out`` only with ``force``). Reads logs (``logs``) and renders with the video renderer
(``video``); nothing else.
"""

from __future__ import annotations

import contextlib
import os
import shutil
import tempfile
from pathlib import Path

from torobo_sim.errors import OutputExists, UserError
from torobo_sim.fileio import check_name_length, check_writable_folder, sync_folder

FORMATS = ("lerobot", "ros2")


def log_files(runs) -> list[Path]:
    """The run logs named by ``runs`` (``logs.reader.collect_log_paths``: files as given,
    folders searched for .mcap logs); UserError for a missing path or when there are none."""
    from torobo_sim.logs.reader import collect_log_paths

    files = collect_log_paths(runs)
    if not files:
        raise UserError("no run logs to export")
    return files


def check_output_folder(out, force: bool) -> Path:
    """An output folder path checked before any work: UserError if it is a file, if it
    exists (without ``force``) or if its parent folder is missing or not writable."""
    out = check_name_length(out)
    if out.exists() and not out.is_dir():
        raise UserError(f"{out}: exists and is not a folder")
    if out.exists() and not force:
        raise OutputExists(f"{out}: output folder exists")
    check_writable_folder(out.parent)
    return out


@contextlib.contextmanager
def atomic_folder(out: Path):
    """Yield a new temp folder beside ``out``; when the block ends without an exception it
    replaces ``out`` (an old ``out`` is moved aside first, then removed), else it is removed."""
    tmp = Path(tempfile.mkdtemp(prefix=f".{out.name}.", suffix=".partial", dir=out.parent))
    try:
        yield tmp
        umask = os.umask(0)
        os.umask(umask)
        os.chmod(tmp, 0o777 & ~umask)  # mkdtemp makes 0700; give the folder normal permissions
        old = None
        if out.exists():
            old = Path(tempfile.mkdtemp(prefix=f".{out.name}.", suffix=".old", dir=out.parent))
            os.replace(out, old / out.name)
        os.replace(tmp, out)
        sync_folder(out.parent)
        if old is not None:
            shutil.rmtree(old, ignore_errors=True)
    except BaseException:
        shutil.rmtree(tmp, ignore_errors=True)
        raise


def export_runs(runs, fmt: str, out, force: bool = False, progress=None, **options) -> dict:
    """Export the run logs ``runs`` (files or folders) as ``fmt`` ('lerobot' or 'ros2') into
    the folder ``out``; ``progress(done, total)`` after each run. Returns a summary dict."""
    if fmt not in FORMATS:
        raise UserError(f"format {fmt!r}: expected one of {', '.join(FORMATS)}")
    files = log_files(runs)
    out = check_output_folder(out, force)
    if any(out.resolve() in f.resolve().parents for f in files):
        raise UserError(f"{out}: is (or holds) an input log's folder; export into a new folder")
    if fmt == "lerobot":
        from torobo_sim.export.lerobot import write_dataset as write
    else:
        from torobo_sim.export.ros2 import write_bags as write
    with atomic_folder(out) as tmp:
        summary = write(files, tmp, progress=progress, **options)
    return {"format": fmt, "out": str(out), "runs": len(files), **summary}
