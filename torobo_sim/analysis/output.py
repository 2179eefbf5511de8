"""The analysis output folder, checked up front: never overwritten without ``force``.
Files in it are written with ``torobo_sim.fileio`` (atomic), into a new folder that replaces
the old one whole when complete (``staged_out_dir``)."""

from __future__ import annotations

import contextlib
import os
import shutil
import tempfile
from pathlib import Path

from torobo_sim.errors import OutputExists, UserError
from torobo_sim.fileio import check_writable_folder, sync_folder


def check_out_dir(out: Path, names, force: bool) -> Path:
    """Refuse, creating nothing, if ``out`` is not a folder, if its parent is missing, if any
    of ``names`` exists in it without ``force``, or if the folder (or, for a new folder, its
    parent) is not writable."""
    out = Path(out)
    if out.exists() and not out.is_dir():
        raise UserError(f"{out}: exists and is not a folder")
    if not out.exists():
        if not out.parent.is_dir():
            raise UserError(f"{out.parent}: output folder's parent does not exist")
        check_writable_folder(out.parent)
        return out
    check_writable_folder(out)
    if not force:
        for n in names:
            if (out / n).exists():
                raise OutputExists(f"{out / n}: output exists")
    return out


def prepare_out_dir(out: Path, names, force: bool) -> Path:
    """``check_out_dir``, then create ``out`` if it is new."""
    out = check_out_dir(out, names, force)
    out.mkdir(exist_ok=True)
    return out


@contextlib.contextmanager
def staged_out_dir(out: Path, names, force: bool):
    """``check_out_dir``, then yield a new hidden folder beside ``out`` to write everything
    into; when the block ends without an exception it takes ``out``'s place in one step
    (``renameat2(RENAME_EXCHANGE)``, or two renames where the file system lacks it) and the
    earlier folder is removed whole (with ``force``: no figure of an earlier analysis stays
    beside the new ones, and a kill leaves the old folder or the new one, never a mix). An
    existing folder without ``force`` (holding none of ``names``) gets the new files moved
    in, each by one rename. On an exception the new folder is removed."""
    out = check_out_dir(Path(out), names, force)
    stage = Path(tempfile.mkdtemp(prefix=f".{out.name}.new-", dir=out.parent))
    try:
        os.chmod(stage, 0o777 & ~_umask())
        yield stage
        if not out.exists():
            os.rename(stage, out)
        elif force:
            _exchange(stage, out)  # stage now holds the earlier folder
            shutil.rmtree(stage, ignore_errors=True)
        else:
            for p in stage.iterdir():
                os.rename(p, out / p.name)
        sync_folder(out.parent)
    finally:
        if stage.exists():
            shutil.rmtree(stage, ignore_errors=True)


def _exchange(a: Path, b: Path) -> None:
    """Swap two folders' names atomically (Linux renameat2 RENAME_EXCHANGE); where that is
    not available, move ``b`` aside and ``a`` into its place."""
    import ctypes

    try:
        libc = ctypes.CDLL(None, use_errno=True)
        at_fdcwd, rename_exchange = -100, 2
        if libc.renameat2(at_fdcwd, os.fsencode(a), at_fdcwd, os.fsencode(b), rename_exchange) == 0:
            return
    except (AttributeError, OSError):
        pass
    aside = b.with_name(f".{b.name}.old-{os.getpid()}")
    os.rename(b, aside)
    os.rename(a, b)
    os.rename(aside, a)


def _umask() -> int:
    mask = os.umask(0)
    os.umask(mask)
    return mask
