"""MuJoCo's two half-steps, callable from compiled (numba) code: ``mj_step1`` and ``mj_step2``
of the very library the ``mujoco`` package runs on, so that ``env.sim`` can run a network
step's 50 physics steps, with the controller and the human between the halves, in one
compiled call instead of some 300 calls from Python.

The ``mujoco`` wheel ships its C library beside its Python module; ``load()`` makes that file's
symbols known to numba's linker (``llvmlite.binding.load_library_permanently``, a ``dlopen`` of
the same file, so the same library and state as the bindings'), and ``mj_step1`` /
``mj_step2`` are numba ``ExternalFunction``s of it. They take the ``mjModel*`` and ``mjData*``
as integers (``MjModel._address``, ``MjData._address``): an address is passed in the same
register as a pointer on every ABI the wheels are built for. ``AVAILABLE`` is False where no
such library file is found; callers then keep the Python loop (same arithmetic, same bits).

One difference from the bindings: these calls do not turn a MuJoCo fatal error into a Python
exception (the bindings do it around each call they make). MuJoCo's own handler then prints the
message and ends the process (exit status 1). During a step MuJoCo raises a fatal error only
when its preallocated arena overflows (the ``<size memory>`` of the MJCF). A run of this model
does not come near it: the scene has no contacts, and a pulled episode's peak use is a few KB of
the 14 MB arena (``arena_headroom``; ``tests/test_sim_env.py`` checks it). Where it did happen,
the run's unfinished log would stay unfinished, never renamed over a finished one.
"""

from __future__ import annotations

import glob
import os

import mujoco
from numba import types

# the file names of MuJoCo's C library in the wheels, by platform
_NAMES = ("libmujoco.so.*", "libmujoco.so", "libmujoco*.dylib", "mujoco.dll")


def library_path() -> str | None:
    """The C library file the ``mujoco`` package loads (None where none is found beside it)."""
    where = os.path.dirname(mujoco.__file__)
    for pattern in _NAMES:
        found = sorted(glob.glob(os.path.join(where, pattern)))
        if found:
            return found[0]
    return None


def load() -> bool:
    """Make the library's symbols resolvable by numba's linker; False where it is not found."""
    import llvmlite.binding as llvm

    path = library_path()
    if path is None:
        return False
    try:
        llvm.load_library_permanently(path)
    except RuntimeError:
        return False
    return True


AVAILABLE = load()

_HALF_STEP = types.void(types.intp, types.intp)  # (const mjModel* m, mjData* d), as addresses
mj_step1 = types.ExternalFunction("mj_step1", _HALF_STEP)
mj_step2 = types.ExternalFunction("mj_step2", _HALF_STEP)


def arena_headroom(data: mujoco.MjData) -> float:
    """The fraction of ``data``'s arena (stack and constraints) that its peak use so far left
    free: 1 - maxuse_arena / narena."""
    return 1.0 - float(data.maxuse_arena) / float(data.narena)
