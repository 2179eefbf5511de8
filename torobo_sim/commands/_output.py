"""Safe output files for commands: refuse to overwrite without --force, write to a temp file
in the same folder and ``os.replace`` it, never leave a half-written file."""

from __future__ import annotations

import contextlib
import os
import tempfile
from pathlib import Path

from torobo_sim.errors import UserError


def check_output(path: str | Path, force: bool) -> Path:
    path = Path(path)
    if path.exists() and not force:
        raise UserError(f"{path}: already exists (use --force to overwrite)")
    if path.exists() and path.is_dir():
        raise UserError(f"{path}: is a directory")
    if not path.parent.is_dir():
        raise UserError(f"{path.parent}: no such directory")
    return path


@contextlib.contextmanager
def atomic_write(path: Path):
    """Yield a temp file object in path's folder; on success it replaces ``path``."""
    fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", suffix=".tmp", dir=path.parent)
    try:
        with os.fdopen(fd, "wb") as f:
            yield f
        umask = os.umask(0)
        os.umask(umask)
        os.chmod(tmp, 0o666 & ~umask)  # mkstemp makes 0600; give the file normal permissions
        os.replace(tmp, path)
    except BaseException:
        with contextlib.suppress(FileNotFoundError):
            os.unlink(tmp)
        raise
