"""What the closed loop computes, step by step: its numerics version, and the libm functions
that give it the same numbers on every CPU.

Bump ``NUMERICS_VERSION`` whenever a run with the same task file, model, policy and seed
would log different step records: a changed equation, constant, integrator, solver option,
float precision, the order of floating-point operations, a random stream's use, or a
dependency update that changes the numbers. The golden test (``tests/test_golden.py``,
``tests/golden/numerics.json``) fails until the version here and the golden fingerprint are
updated together (``python -m torobo_sim.runner.golden --write``); every log records the
version in its ``provenance`` record, every study block records it in its header, and a
block made with another version is listed as stale by ``torobo-sim docs --check``.

Do not bump it for changes that leave the step records as they were (logging, analysis,
docs, speed-ups that are bit-identical).
"""

import math as _math

import numpy as _np

NUMERICS_VERSION = 1


# ----------------------------------------------------------------------- libm, elementwise
#
# numpy's float64 exp, log, arctanh (and most of its transcendental ufuncs) are libm's on an
# x86-64 CPU without AVX-512, and SVML-derived code of their own on one with it (numpy 2's
# X86_V4 dispatch): a run that calls them logs other numbers on such a CPU, and the loop's
# chaos makes those last bits a different run within a few hundred steps. The closed loop's
# transcendental functions of arrays therefore go through these, which call libm (Python's
# ``math``) element by element: the numbers numpy gives without AVX-512, on every CPU.
# (``np.tanh`` is numpy's own SIMD code on every CPU with AVX2, with or without AVX-512, and
# stays: the reference numerics were made with it. docs/closed_loop.md, "The same numbers on
# every CPU".)


def _exp1(v: float) -> float:
    try:
        return _math.exp(v)
    except OverflowError:  # numpy: inf
        return _math.inf


def _log1(v: float) -> float:
    if v > 0:
        return _math.log(v)
    return -_math.inf if v == 0 else _math.nan  # numpy: log 0 = -inf, log of a negative or NaN = NaN


def _atanh1(v: float) -> float:
    if -1.0 < v < 1.0:
        return _math.atanh(v)
    if v == 1.0 or v == -1.0:
        return _math.copysign(_math.inf, v)
    return _math.nan


def _elementwise(f, x) -> _np.ndarray:
    a = _np.asarray(x, dtype=_np.float64)
    return _np.fromiter(map(f, a.ravel().tolist()), dtype=_np.float64, count=a.size).reshape(a.shape)


def exp(x) -> _np.ndarray:
    """e^x of each element (float64), by libm: ``np.exp`` as it is without AVX-512."""
    return _elementwise(_exp1, x)


def log(x) -> _np.ndarray:
    """ln x of each element (float64), by libm: ``np.log`` as it is without AVX-512."""
    return _elementwise(_log1, x)


def arctanh(x) -> _np.ndarray:
    """artanh x of each element (float64), by libm: ``np.arctanh`` as it is without AVX-512."""
    return _elementwise(_atanh1, x)
