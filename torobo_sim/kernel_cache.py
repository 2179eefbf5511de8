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
"""

from __future__ import annotations

import ast
import hashlib
import importlib.util
import os
import tempfile
from pathlib import Path

STAMP_SUFFIX = ".torobo-sources"  # beside numba's index files: the digest the cache was built from


PACKAGE = "torobo_sim"


def _origin(name: str) -> Path | None:
    """The source file of module ``name``, or None if ``name`` is not a module."""
    try:
        spec = importlib.util.find_spec(name)
    except (ImportError, ValueError):
        return None
    return Path(spec.origin) if spec is not None and spec.origin and spec.origin.endswith(".py") else None


def _imported(path: Path, package: str) -> set[str]:
    """The modules of ``package`` that the source ``path`` imports anywhere (``import
    torobo_sim.x``, ``from torobo_sim.x import y``, where y may itself be a module)."""
    names = set()
    for node in ast.walk(ast.parse(path.read_bytes())):
        if isinstance(node, ast.Import):
            names |= {a.name for a in node.names if a.name.split(".")[0] == package}
        elif isinstance(node, ast.ImportFrom) and node.module and node.module.split(".")[0] == package and not node.level:
            names.add(node.module)
            names |= {f"{node.module}.{a.name}" for a in node.names if _origin(f"{node.module}.{a.name}")}
    return names


def project_sources(module_file: str, package: str = PACKAGE) -> list[Path]:
    """``module_file`` and the files of the modules of ``package`` it imports, directly or
    through others (packages' ``__init__`` included), sorted."""
    seen, todo = {Path(module_file).resolve()}, [Path(module_file)]
    while todo:
        for name in _imported(todo.pop(), package):
            parts = name.split(".")
            for k in range(1, len(parts) + 1):  # a.b.c imports a and a.b too
                f = _origin(".".join(parts[:k]))
                if f is not None and f.resolve() not in seen:
                    seen.add(f.resolve())
                    todo.append(f)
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


def guard(namespace: dict, package: str = PACKAGE) -> bool:
    """Empty numba's cache of the cached kernels in ``namespace`` (a module's ``globals()``)
    when the module's sources (``project_sources``) differ from those the cache was built from;
    return whether it did. A cache folder that cannot be written is left to numba."""
    kernels = _cached_kernels(namespace)
    if not kernels:
        return False
    digest = sources_digest(namespace["__file__"], package)
    stamp = Path(kernels[0]._cache._cache_path) / (Path(namespace["__file__"]).stem + STAMP_SUFFIX)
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
