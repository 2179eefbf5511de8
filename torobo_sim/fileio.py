"""Output files that are never half-written and never overwritten by accident.

Every command checks its outputs with ``check_output_path`` before doing any work, and
writes each file through ``atomic_write`` (or ``atomic_path`` for a writer that takes a file
name): a temp file in the same folder, fsynced, renamed into place when complete, and the
folder fsynced, so that after a crash the path holds either the old file or the whole new one.
A file written in place as it streams (the MCAP log's ``.partial``) finishes with the same
primitives: ``sync_file`` and ``commit``.
"""

from __future__ import annotations

import contextlib
import hashlib
import json
import os
import tempfile
from pathlib import Path

from torobo_sim.errors import OutputExists, UserError


def check_output_path(path: str | os.PathLike, force: bool = False) -> Path:
    """Validate an output file path before any work starts: UserError if it exists (without
    ``force``) or is a folder, if its folder is missing, or if the folder is not writable."""
    path = Path(path)
    if path.is_dir():
        raise UserError(f"{path}: is a folder, expected a file path")
    if path.exists() and not force:
        raise OutputExists(f"{path}: output file exists")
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


def sync_file(f) -> None:
    """Flush a file object and fsync it: its bytes are on the disk, not only in the page cache."""
    f.flush()
    os.fsync(f.fileno())


def sync_folder(folder: str | os.PathLike) -> None:
    """fsync a folder, so that a name just created or replaced in it survives a crash."""
    fd = os.open(folder, os.O_RDONLY | getattr(os, "O_DIRECTORY", 0))
    try:
        os.fsync(fd)
    finally:
        os.close(fd)


def commit(tmp: str | os.PathLike, path: str | os.PathLike) -> None:
    """Move the finished, fsynced file ``tmp`` onto ``path`` (same folder) in one step
    (os.replace), then fsync the folder so that the new name is on the disk too."""
    os.replace(tmp, path)
    sync_folder(Path(path).parent)


@contextlib.contextmanager
def atomic_path(path: str | os.PathLike, suffix: str = ".tmp"):
    """Yield the path of a new empty temp file beside ``path``, for a writer that takes a file
    name. When the block ends without an exception the temp file is fsynced, given normal
    permissions and committed onto ``path``; otherwise it is removed."""
    path = Path(path)
    fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", suffix=suffix, dir=path.parent)
    os.close(fd)
    try:
        yield Path(tmp)
        with open(tmp, "rb+") as f:  # the writer may have closed it already: fsync by name
            os.fsync(f.fileno())
        os.chmod(tmp, 0o666 & ~_umask())  # mkstemp makes 0600; give the file normal permissions
        commit(tmp, path)
    except BaseException:
        with contextlib.suppress(FileNotFoundError):
            os.unlink(tmp)
        raise


@contextlib.contextmanager
def atomic_write(path: str | os.PathLike):
    """Yield a binary file object on a temp file beside ``path``; when the block ends
    without an exception the file replaces ``path`` durably (``atomic_path``), otherwise it
    is removed."""
    with atomic_path(path) as tmp, open(tmp, "wb") as f:
        yield f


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
