"""Output files that are never half-written and never overwritten by accident.

Every command checks its outputs with ``check_output_path`` before doing any work, and
writes each file through ``atomic_write`` (a temp file in the same folder, renamed into
place when complete).
"""

from __future__ import annotations

import contextlib
import hashlib
import json
import os
import tempfile
from pathlib import Path

from torobo_sim.errors import UserError


def check_output_path(path: str | os.PathLike, force: bool = False) -> Path:
    """Validate an output file path before any work starts: UserError if it exists (without
    ``force``) or is a folder, if its folder is missing, or if the folder is not writable."""
    path = Path(path)
    if path.is_dir():
        raise UserError(f"{path}: is a folder, expected a file path")
    if path.exists() and not force:
        raise UserError(f"{path}: output file exists (use --force to overwrite)")
    check_writable_folder(path.parent)
    return path


def check_writable_folder(folder: str | os.PathLike) -> Path:
    """UserError unless ``folder`` exists and a file can be created in it."""
    folder = Path(folder)
    if not folder.is_dir():
        raise UserError(f"{folder}: output folder does not exist")
    try:  # os.access says yes to root even where writing fails; try it
        tempfile.TemporaryFile(dir=folder).close()
    except OSError:
        raise UserError(f"{folder}: output folder is not writable") from None
    return folder


@contextlib.contextmanager
def atomic_write(path: str | os.PathLike):
    """Yield a binary file object on a temp file beside ``path``; when the block ends
    without an exception it replaces ``path``, otherwise it is removed."""
    path = Path(path)
    fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", suffix=".tmp", dir=path.parent)
    try:
        with os.fdopen(fd, "wb") as f:
            yield f
        os.chmod(tmp, 0o666 & ~_umask())  # mkstemp makes 0600; give the file normal permissions
        os.replace(tmp, path)
    except BaseException:
        with contextlib.suppress(FileNotFoundError):
            os.unlink(tmp)
        raise


def _umask() -> int:
    mask = os.umask(0)
    os.umask(mask)
    return mask


def write_text(path, text: str) -> Path:
    with atomic_write(path) as f:
        f.write(text.encode())
    return Path(path)


def write_json(path, data) -> Path:
    return write_text(path, json.dumps(data, indent=2, allow_nan=False) + "\n")


def sha256_file(path) -> str:
    """Hex SHA-256 of a file's bytes (models and logs are identified by it)."""
    h = hashlib.sha256()
    with open(path, "rb") as f:
        for block in iter(lambda: f.read(1 << 20), b""):
            h.update(block)
    return h.hexdigest()
