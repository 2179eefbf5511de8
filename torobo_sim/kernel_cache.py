"""numba's on-disk kernel cache, kept true to every source a kernel was compiled from.

numba keys a cached kernel (``@njit(cache=True)``) on its own source file, by modification time
and size, and on its own bytecode: an edit to another file it calls into (an ``intrinsic``, a
kernel inlined from another module) or whose constants it freezes at compile time (a module
constant is compiled in as a literal) leaves the old machine code in use, with no warning
(numba's documented limitation). In an editable install, a ``git pull`` that changes only such
a file would keep running the code before the pull.

So each module with cached kernels ends with ``kernel_cache.guard(globals())``. It hashes the
module's file and the file of every project module it imports, directly or through others
(``project_sources``: read from the import statements, so no list can drift), and when the
digest differs from the one recorded beside numba's index it empties the cache of every cached
kernel of the module (numba then compiles them again on their next call and caches the new
code), and records the digest. A change anywhere in those files costs one compile; stale code
costs wrong answers. It runs at import, before any kernel is called; two processes importing
at once both empty the cache and both record the same digest.

numba stores its index and machine code as pickles, and loading a pickle runs code. So before
numba reads anything the guard checks who could have placed those files (``distrust``): the
cache folder and every ``.nbi``/``.nbc`` file in it must belong to this user (or root) and be
writable by no one else: not by others, and by the group only when it is this user's own
private group. Otherwise the module's kernels do not use the disk cache at all (they compile
in memory, as without ``cache=True``), and one line on stderr names the folder and why.
"""

from __future__ import annotations

import ast
import functools
import hashlib
import importlib.util
import os
import stat
import sys
import tempfile
from pathlib import Path

STAMP_SUFFIX = ".torobo-sources"  # beside numba's index files: the digest the cache was built from


PACKAGE = "torobo_sim"


def _module_file(root: Path, name: str) -> Path | None:
    """The source file of module ``name`` (dotted, its first part the package at ``root``), or
    None if it is not a module there (a name imported from a module, say). Found by path,
    without importing anything."""
    base = root.joinpath(*name.split(".")[1:])
    for f in (base.with_suffix(".py") if base != root else None, base / "__init__.py"):
        if f is not None and f.is_file():
            return f
    return None


def _statements(nodes):
    """Every statement of ``nodes`` and, depth first, of the blocks nested in them (an import is
    always a statement, so expressions need no visit)."""
    for node in nodes:
        yield node
        for block in ("body", "orelse", "finalbody", "handlers", "cases"):
            inner = getattr(node, block, None)
            if isinstance(inner, list):
                yield from _statements(inner)


@functools.lru_cache(maxsize=None)
def _imported(path: Path, root: Path, package: str) -> frozenset[str]:
    """The modules of ``package`` (at ``root``) that the source ``path`` imports anywhere, in a
    function too: ``import package.x``, ``from package.x import y`` (y may itself be a module)
    and relative imports. Parsed once per process: the guards of several modules share files."""
    own = [package, *path.relative_to(root).with_suffix("").parts]  # path's own dotted name
    if own[-1] == "__init__":
        own.pop()
    names = set()
    for node in _statements(ast.parse(path.read_bytes()).body):
        if isinstance(node, ast.Import):
            names |= {a.name for a in node.names if a.name.split(".")[0] == package}
        elif isinstance(node, ast.ImportFrom):
            if node.level:  # relative: from the package path's module lies in, ``level - 1`` up
                pkg = own[:len(own) - node.level + (path.name == "__init__.py")]
                module = ".".join(pkg + ([node.module] if node.module else []))
            else:
                module = node.module or ""
            if module.split(".")[0] != package:
                continue
            names.add(module)
            names |= {f"{module}.{a.name}" for a in node.names if _module_file(root, f"{module}.{a.name}")}
    return frozenset(names)


def project_sources(module_file: str, package: str = PACKAGE) -> list[Path]:
    """``module_file`` and the files of the modules of ``package`` it imports, directly or
    through others (packages' ``__init__`` included), sorted. ``package`` is found by its
    import spec; nothing else is imported."""
    root = Path(importlib.util.find_spec(package).origin).parent.resolve()
    first = Path(module_file).resolve()
    seen, todo = {first}, [first]
    while todo:
        for name in _imported(todo.pop(), root, package):
            parts = name.split(".")
            for k in range(1, len(parts) + 1):  # a.b.c imports a and a.b too
                f = _module_file(root, ".".join(parts[:k]))
                if f is not None and f.resolve() not in seen:
                    seen.add(f.resolve())
                    todo.append(f.resolve())
    return sorted(seen)


def sources_digest(module_file: str, package: str = PACKAGE) -> str:
    """sha256 over the names and bytes of ``project_sources(module_file, package)``."""
    h = hashlib.sha256()
    for f in project_sources(module_file, package):
        h.update(f.name.encode() + b"\0" + f.read_bytes() + b"\0")
    return h.hexdigest()


def _cached_kernels(namespace: dict) -> list:
    """The dispatchers in ``namespace`` compiled with ``cache=True`` (their ``_cache`` is numba's
    on-disk cache; the others have a no-op one without a path)."""
    return [obj for obj in namespace.values()
            if getattr(getattr(obj, "_cache", None), "_cache_path", None) is not None
            and getattr(obj, "py_func", None) is not None and obj.py_func.__module__ == namespace["__name__"]]


CACHE_SUFFIXES = (".nbi", ".nbc")  # numba's index and data files: pickles


@functools.lru_cache(maxsize=None)
def _private_group(gid: int, uid: int) -> bool:
    """Whether group ``gid`` is ``uid``'s own: its primary group, with no other listed member and
    no other user's primary group (a user-private group, as a 002 umask expects). Asked once
    per process: the user database may be large."""
    try:
        import grp
        import pwd

        if pwd.getpwuid(uid).pw_gid != gid or set(grp.getgrgid(gid).gr_mem) - {pwd.getpwuid(uid).pw_name}:
            return False
        return not any(u.pw_gid == gid and u.pw_uid != uid for u in pwd.getpwall())
    except (ImportError, KeyError):
        return False


def distrust(folder: Path, uid: int | None = None) -> str | None:
    """Why numba's cache in ``folder`` must not be read (a file in it another user may have
    placed), or None when it may: the folder and each of its ``CACHE_SUFFIXES`` files belong to
    ``uid`` (default this process's user) or root, and no one else can write them (the group
    only when it is ``uid``'s private group, ``_private_group``). A folder that does not exist yet
    is trusted: numba creates it, as this user. Without POSIX owners (Windows) there is nothing
    to check here: None."""
    if uid is None and not hasattr(os, "getuid"):
        return None
    uid = os.getuid() if uid is None else uid
    try:
        entries = [folder, *(f for f in folder.iterdir() if f.suffix in CACHE_SUFFIXES)]
    except FileNotFoundError:
        return None
    except OSError as e:
        return f"cannot be listed ({e.strerror})"
    for f in entries:
        try:
            st = f.stat()
        except OSError:
            continue  # gone since the listing: nothing to read
        what = "the folder" if f == folder else f.name
        if st.st_uid not in (uid, 0):
            return f"{what} belongs to another user (uid {st.st_uid})"
        if st.st_mode & stat.S_IWOTH:
            return f"{what} is writable by every user"
        if st.st_mode & stat.S_IWGRP and not _private_group(st.st_gid, uid):
            return f"{what} is writable by group {st.st_gid}, which has other users"
    return None


def _refuse_cache(kernels: list, folder: Path, why: str) -> None:
    """Turn off the on-disk cache of ``kernels`` (numba's ``NullCache``: compile in memory) and
    say so on one line."""
    from numba.core.caching import NullCache

    for k in kernels:
        k._cache = NullCache()
    print(f"torobo_sim: numba's kernel cache {folder} is not read: {why} (the kernels compile in memory)",
          file=sys.stderr)


def guard(namespace: dict, package: str = PACKAGE) -> bool:
    """Empty numba's cache of the cached kernels in ``namespace`` (a module's ``globals()``)
    when the module's sources (``project_sources``) differ from those the cache was built from;
    return whether it did. A cache folder that cannot be written is left to numba; one that
    another user could have written to (``distrust``) is not used at all."""
    kernels = _cached_kernels(namespace)
    if not kernels:
        return False
    folder = Path(kernels[0]._cache._cache_path)
    why = distrust(folder)
    if why is not None:
        _refuse_cache(kernels, folder, why)
        return False
    digest = sources_digest(namespace["__file__"], package)
    stamp = folder / (Path(namespace["__file__"]).stem + STAMP_SUFFIX)
    try:
        if stamp.read_text() == digest:
            return False
    except OSError:
        pass  # no stamp yet (a fresh cache, or one from before this guard): empty it to be sure
    try:
        for k in kernels:
            k._cache.flush()
        stamp.parent.mkdir(parents=True, exist_ok=True)
        fd, tmp = tempfile.mkstemp(dir=stamp.parent, prefix=stamp.name, suffix=".tmp")
        with os.fdopen(fd, "w") as f:
            f.write(digest)
        os.replace(tmp, stamp)
    except (OSError, AttributeError):  # not writable, or numba's cache internals moved: numba's own rules
        return False
    return True
