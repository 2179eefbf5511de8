"""Writing analysis outputs: checked up front, each file written to a temp file in the same
folder and moved into place, never overwritten without ``force``."""

from __future__ import annotations

import json
import os
import tempfile
from pathlib import Path

from torobo_sim.errors import UserError


def prepare_out_dir(out: Path, names, force: bool) -> Path:
    """Create ``out`` (its parent must exist) and refuse if any of ``names`` exists there
    without ``force``."""
    out = Path(out)
    if out.exists() and not out.is_dir():
        raise UserError(f"{out}: exists and is not a folder")
    if not out.exists():
        if not out.parent.is_dir():
            raise UserError(f"{out.parent}: output folder's parent does not exist")
        out.mkdir()
    if not os.access(out, os.W_OK | os.X_OK):
        raise UserError(f"{out}: output folder is not writable")
    if not force:
        for n in names:
            if (out / n).exists():
                raise UserError(f"{out / n}: output exists (use --force to overwrite)")
    return out


def atomic_write(path: Path, write) -> Path:
    """Call ``write(tmp_path)`` on a temp file beside ``path``, then rename it into place."""
    path = Path(path)
    fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", suffix=path.suffix, dir=path.parent)
    os.close(fd)
    try:
        write(Path(tmp))
        os.chmod(tmp, 0o666 & ~_umask())
        os.replace(tmp, path)
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise
    return path


def _umask() -> int:
    mask = os.umask(0)
    os.umask(mask)
    return mask


def write_text(path: Path, text: str) -> Path:
    return atomic_write(path, lambda p: p.write_text(text))


def write_json(path: Path, data) -> Path:
    return write_text(path, json.dumps(data, indent=2, allow_nan=False) + "\n")
