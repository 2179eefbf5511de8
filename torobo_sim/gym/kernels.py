"""The numba kernels an environment runs, and the one line said before they compile.

Every kernel is ``@njit(cache=True)``: the first process compiles it (about 5 s for the
robot-level environments, about 40 s more for the PV-RNN's error regression, on two cores)
and writes numba's cache beside its module (or under ``NUMBA_CACHE_DIR``); later processes
load it. ``announce_compile(level)`` prints "compiling kernels (once, about N s)" to stderr
before the first environment of a process builds, when a kernel of that level has no cache
entry for this numba and this source; it says nothing when all are cached.
"""

from __future__ import annotations

import importlib
import sys

# (module, kernel): the dispatchers each level's step calls (inline helpers are compiled into them).
# The physics enters numba once per network step, through _physics_steps (the controller's and the
# human's kernels and the checks are compiled into it); where MuJoCo's C library is not found
# (env/mujoco_c.py), the Python loop calls each of those per physics step instead.
COMPILED_LOOP = (("torobo_sim.env.sim", "_physics_steps"),)
PYTHON_LOOP = (("torobo_sim.human.scripted", "_human_kernel"), ("torobo_sim.robot.controller", "_control_kernel"),
               ("torobo_sim.env.sim", "_forces_fault"), ("torobo_sim.env.sim", "_state_fault"))
# The error regression enters numba once per ER step, through _optimise (its callees are linked into it).
NETWORK_KERNELS = (("torobo_sim.pvrnn.fast", "_optimise"),)
LEVELS = {"robot": ((), 5), "meta_prior": (NETWORK_KERNELS, 45)}  # level: (kernels besides the physics', s)

_announced: set[str] = set()


def kernels(level: str) -> tuple:
    """The (module, kernel) names of ``level`` ('robot' or 'meta_prior')."""
    from torobo_sim.env import mujoco_c

    return (COMPILED_LOOP if mujoco_c.AVAILABLE else PYTHON_LOOP) + LEVELS[level][0]


def dispatchers(level: str) -> list:
    """The numba dispatchers of ``level`` ('robot' or 'meta_prior')."""
    return [getattr(importlib.import_module(m), name) for m, name in kernels(level)]


def is_cached(dispatcher) -> bool:
    """Whether numba's cache holds a compiled entry of ``dispatcher`` for this source and
    this numba (its index file, which numba itself discards on a source or version change)."""
    try:
        return bool(dispatcher._cache._cache_file._load_index())
    except Exception:  # noqa: BLE001 - numba's cache internals moved: say it may compile
        return False


def announce_compile(level: str, stream=None) -> bool:
    """Print the compile line once per process and level if a kernel is not cached; returns
    whether it printed."""
    if level in _announced:
        return False
    _announced.add(level)
    if all(is_cached(d) for d in dispatchers(level)):
        return False
    print(f"compiling kernels (once, about {LEVELS[level][1]} s)", file=stream or sys.stderr, flush=True)
    return True


def cache_stats(level: str) -> dict:
    """{kernel: (cache hits, cache misses)} of this process so far (numba's dispatcher stats)."""
    return {d.__name__: (sum(d.stats.cache_hits.values()), sum(d.stats.cache_misses.values()))
            for d in dispatchers(level)}
