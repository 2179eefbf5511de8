"""Output files that are never half-written and never overwritten by accident.

Every command checks its outputs with ``check_output_path`` before doing any work, and
writes each file through ``atomic_write`` (or ``atomic_path`` for a writer that takes a file
name): a temp file in the same folder, fsynced, renamed into place when complete, and the
folder fsynced, so that after a crash the path holds either the old file or the whole new one.
A file written in place as it streams (the MCAP log's ``.partial``) finishes with the same
primitives: ``sync_file`` and ``commit``.

One writer per output: every writer holds ``output_lock(path)`` (an exclusive ``flock`` on
``PATH.lock`` beside the output, which names its holder) while it writes, and gives each of
its temp files a name of its own; a second writer of the same path is refused with a
one-line error naming the first. Outputs are regular files: an existing device node, FIFO or
socket at the path is refused even with ``force``. A full disk (ENOSPC, EDQUOT, EFBIG) while
writing is a one-line ``UserError`` naming the file (``disk_errors``), and the temp file is
removed.

Shared folders (docs/robustness.md, "Security"): lock files are opened with ``O_NOFOLLOW |
O_CLOEXEC`` and refused when they are a symlink or not a regular file, so a link planted at
``PATH.lock`` is never followed; names too long for the temp files and locks beside them, and an
immutable or append-only target under ``force``, are refused before any work
(``check_output_path``); an output path equal to one of the command's inputs is refused
(``refuse_same``).
"""

from __future__ import annotations

import contextlib
import errno
import fcntl
import hashlib
import json
import os
import sys
import tempfile
import time
from pathlib import Path

from torobo_sim.errors import OutputExists, UserError


def check_output_path(path: str | os.PathLike, force: bool = False) -> Path:
    """Validate an output file path before any work starts: UserError if it exists (without
    ``force``) or is a folder, if its folder is missing, or if the folder is not writable."""
    path = check_name_length(path)  # first: a name too long makes every stat below fail
    if path.is_dir():
        raise UserError(f"{path}: is a folder, expected a file path")
    if path.exists() and not path.is_file():
        raise UserError(f"{path}: not a regular file (a device, FIFO or socket); outputs must be regular files")
    holder = lock_holder(path)
    if holder is not None:
        raise UserError(f"{path}: being written by another process ({holder})")
    if path.exists() and not force:
        raise OutputExists(f"{path}: output file exists")
    if path.exists():
        check_replaceable(path)
    check_writable_folder(path.parent)
    return path


# The longest output file name (bytes): the file system allows 255, and the names beside an
# output (``.NAME.<random>.tmp``, ``NAME.<token>.partial``, ``NAME.lock``,
# ``NAME.interrupted.mcap``) add up to 24 bytes. The longest whole path: PATH_MAX (4096) less
# the same margin.
MAX_NAME_BYTES = 255 - 24
MAX_PATH_BYTES = 4096 - 64


def check_name_length(path: str | os.PathLike) -> Path:
    """UserError if ``path``'s file name (or the whole path) is too long for the temp files
    and the lock written beside it (``MAX_NAME_BYTES``, ``MAX_PATH_BYTES``)."""
    path = Path(path)
    name = len(os.fsencode(path.name))
    if name > MAX_NAME_BYTES:
        raise UserError(f"{str(path)[:60]}...: file name of {name} bytes, longer than {MAX_NAME_BYTES} "
                        "(the temp file and the lock beside it need room)")
    whole = len(os.fsencode(str(path.absolute())))
    if whole > MAX_PATH_BYTES:
        raise UserError(f"{str(path)[:60]}...: path of {whole} bytes, longer than {MAX_PATH_BYTES}")
    return path


# Linux inode flags (FS_IOC_GETFLAGS): a file with either cannot be replaced, even by root.
_FS_IOC_GETFLAGS = 0x80086601
_FS_IMMUTABLE_FL, _FS_APPEND_FL = 0x10, 0x20


def check_replaceable(path: str | os.PathLike) -> None:
    """UserError if the existing file ``path`` is immutable or append-only (``chattr +i/+a``):
    ``os.replace`` onto it would fail only after all the work."""
    import array

    try:
        fd = os.open(path, os.O_RDONLY | os.O_NOFOLLOW | os.O_CLOEXEC | os.O_NONBLOCK)
    except OSError:
        return  # unreadable: the rename decides (and says so in one line, ``commit``)
    try:
        buf = array.array("l", [0])
        fcntl.ioctl(fd, _FS_IOC_GETFLAGS, buf, True)
        flags = buf[0]
    except OSError:  # a file system without inode flags
        return
    finally:
        os.close(fd)
    if flags & (_FS_IMMUTABLE_FL | _FS_APPEND_FL):
        kind = "immutable" if flags & _FS_IMMUTABLE_FL else "append-only"
        raise UserError(f"{path}: the file is {kind} (chattr); it cannot be replaced, even with force")


def same_file(a: str | os.PathLike, b: str | os.PathLike) -> bool:
    """Do ``a`` and ``b`` name the same file (resolved paths, or one inode: hard links)?"""
    a, b = Path(a), Path(b)
    if a.resolve() == b.resolve():
        return True
    try:
        return os.path.samefile(a, b)
    except OSError:
        return False


def refuse_same(out: str | os.PathLike | None, *inputs) -> None:
    """UserError if the output ``out`` is one of the command's ``inputs``, lies in an input
    folder where it is (or would be taken for) an input (an existing file, or a ``.mcap``),
    or is an output folder that holds one of them: writing it would destroy the input, with
    or without force. A name too long is refused first (``check_name_length``)."""
    if out is None:
        return
    out = check_name_length(out)
    for i in inputs:
        if i is None:
            continue
        i = Path(i)
        if same_file(out, i):
            raise UserError(f"{out}: the output is the input {i}; choose another output path")
        if i.is_dir() and out.resolve().is_relative_to(i.resolve()) and (out.exists() or out.suffix == ".mcap"):
            raise UserError(f"{out}: the output is an input in the folder {i}; choose another output path")
        if out.is_dir() and i.resolve().is_relative_to(out.resolve()):
            raise UserError(f"{out}: the output folder holds the input {i}; choose another output folder")


# errno values that mean "the disk (or the quota, or the file-size limit) is full".
DISK_FULL = (errno.ENOSPC, errno.EDQUOT, errno.EFBIG)


@contextlib.contextmanager
def disk_errors(path):
    """Turn a full disk while writing ``path`` into a one-line UserError naming the file."""
    try:
        yield
    except OSError as e:
        if e.errno in DISK_FULL:
            raise UserError(f"{path}: {os.strerror(e.errno).lower()} ({errno.errorcode[e.errno]}) while writing; "
                            "nothing was kept") from None
        raise


def lock_path(path: str | os.PathLike) -> Path:
    path = Path(path)
    return path.with_name(path.name + ".lock")


HOLDER_WAIT_S = 0.5  # how long a refused writer waits for the holder's text: a holder writes it
# right after taking the lock, so a reader that comes in between would otherwise find it empty


def _holder_text(fd: int) -> str:
    """The text the holder of the lock on ``fd`` wrote (``OutputLock.acquire``: its pid and command
    line), waiting up to ``HOLDER_WAIT_S`` for it; "unknown process" if none comes."""
    deadline = time.monotonic() + HOLDER_WAIT_S
    while True:
        text = os.pread(fd, 512, 0).decode(errors="replace").strip()
        if text or time.monotonic() >= deadline:
            return text or "unknown process"
        time.sleep(0.01)


def lock_holder(path: str | os.PathLike) -> str | None:
    """Who holds ``output_lock(path)`` now (the text its holder wrote), or None if nobody."""
    lp = lock_path(path)
    try:
        fd = os.open(lp, os.O_RDONLY | os.O_NOFOLLOW | os.O_CLOEXEC | os.O_NONBLOCK)
    except OSError as e:
        if e.errno == errno.ELOOP:  # a planted link: nobody of ours holds it
            raise UserError(f"{lp}: lock file is a symlink; remove it") from None
        return None
    if not _is_regular(fd):
        os.close(fd)
        raise UserError(f"{lp}: lock file is not a regular file; remove it")
    try:
        try:
            fcntl.flock(fd, fcntl.LOCK_SH | fcntl.LOCK_NB)
        except BlockingIOError:
            return _holder_text(fd)
        fcntl.flock(fd, fcntl.LOCK_UN)
        return None
    finally:
        os.close(fd)


def clear_stale_lock(path: str | os.PathLike) -> None:
    """Remove the lock file a killed writer of ``path`` left, unless someone holds it now."""
    if lock_holder(path) is None:
        with contextlib.suppress(FileNotFoundError):
            os.unlink(lock_path(path))


class OutputLock:
    """An exclusive lock on an output path, held by one writer from before its first byte to
    after its rename: ``flock`` on ``PATH.lock`` (released by the kernel if the process dies,
    so a lock file left by a killed run is free to take), with the holder's pid and command
    line written into it. ``acquire`` raises a one-line UserError naming the holder."""

    def __init__(self, path: str | os.PathLike):
        self.path = Path(path)
        self.file = lock_path(path)
        self._fd = None

    def acquire(self) -> "OutputLock":
        while True:
            try:  # never follow a link planted at PATH.lock, never hand the fd to a child
                fd = os.open(self.file, os.O_RDWR | os.O_CREAT | os.O_NOFOLLOW | os.O_CLOEXEC | os.O_NONBLOCK,
                             0o666 & ~_umask())
            except OSError as e:
                if e.errno == errno.ELOOP:
                    raise UserError(f"{self.file}: lock file is a symlink; remove it") from None
                if e.errno == errno.ENAMETOOLONG:
                    raise UserError(f"{self.file}: file name too long") from None
                raise
            if not _is_regular(fd):
                os.close(fd)
                raise UserError(f"{self.file}: lock file is not a regular file; remove it")
            try:
                fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
            except BlockingIOError:
                holder = _holder_text(fd)
                os.close(fd)
                raise UserError(f"{self.path}: being written by another process ({holder})") from None
            except OSError:
                os.close(fd)
                raise
            try:  # the holder before us may have removed the file between our open and our lock
                same = os.fstat(fd).st_ino == os.stat(self.file).st_ino
            except FileNotFoundError:
                same = False
            if same:
                break
            os.close(fd)
        os.ftruncate(fd, 0)
        os.pwrite(fd, f"pid {os.getpid()}: {' '.join(sys.argv)[:400]}\n".encode(), 0)
        self._fd = fd
        return self

    def release(self) -> None:
        if self._fd is None:
            return
        with contextlib.suppress(FileNotFoundError):
            os.unlink(self.file)
        os.close(self._fd)  # closing releases the flock
        self._fd = None

    def __enter__(self):
        return self.acquire()

    def __exit__(self, *exc):
        self.release()
        return False


def output_lock(path: str | os.PathLike) -> OutputLock:
    """Context manager: hold the exclusive writer's lock on ``path`` (``OutputLock``)."""
    return OutputLock(path)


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
    try:
        os.replace(tmp, path)
    except PermissionError as e:  # an immutable target, a sticky folder of another user
        raise UserError(f"{path}: cannot be replaced ({os.strerror(e.errno).lower()})") from None
    sync_folder(Path(path).parent)


@contextlib.contextmanager
def atomic_path(path: str | os.PathLike, suffix: str = ".tmp"):
    """Yield the path of a new empty temp file beside ``path``, for a writer that takes a file
    name. When the block ends without an exception the temp file is fsynced, given normal
    permissions and committed onto ``path``; otherwise it is removed."""
    path = Path(path)
    if path.exists() and not path.is_file():
        raise UserError(f"{path}: not a regular file (a device, FIFO or socket); outputs must be regular files")
    check_name_length(path)
    with output_lock(path), disk_errors(path):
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


def _is_regular(fd: int) -> bool:
    import stat

    return stat.S_ISREG(os.fstat(fd).st_mode)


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
