"""The fast path's reference exp (``pvrnn/libm_exp.py``): the C library's exp, bit for bit, in
vector registers. Checked against the C library itself (numba's ``math.exp`` is its call)."""

import math
import platform

import llvmlite.binding as llvm
import numba as nb
import numpy as np
import pytest

from torobo_sim.pvrnn import libm_exp as LE
from torobo_sim.pvrnn.simd import VECTOR_BYTES


def _glibc_with_fma() -> bool:
    """glibc 2.28 or later (the table-driven exp) on a CPU with FMA (its FMA build)."""
    name, version = platform.libc_ver()
    if name != "glibc" or tuple(int(v) for v in version.split(".")[:2]) < (2, 28):
        return False
    return "+fma" in llvm.get_host_cpu_features().flatten().split(",")


needs_glibc = pytest.mark.skipif(not _glibc_with_fma(), reason=(
    "the C library here is not glibc >= 2.28 on a CPU with FMA, whose exp the reference is "
    f"({platform.libc_ver()}); libm_exp still computes that exp, but there is nothing to check it against"))


@nb.njit(cache=False, fastmath=False, error_model="numpy")
def _libm(x, out, c):
    for i in range(x.shape[0]):
        out[i] = math.exp(c * x[i])


@nb.njit(cache=False, fastmath=False, error_model="numpy")
def _row(x, out, c):
    LE.exp_row(x, out, x.shape[0], c)


@nb.njit(cache=False, fastmath=False, error_model="numpy")
def _scalar(x, out, c):
    for i in range(x.shape[0]):
        out[i] = LE.exp(c * x[i])


def _blocks(vector_bytes):
    blocks = LE.make_exp_blocks(vector_bytes)

    @nb.njit(cache=False, fastmath=False, error_model="numpy")
    def run(x, out, c):
        blocks(x, out, x.shape[0], c, LE.TAB)
    return run


EDGES = [0.0, -0.0, 1e-300, -1e-300, 5e-324, -5e-324, 2.0 ** -54, -2.0 ** -54, np.nextafter(2.0 ** -54, 0),
         512.0, -512.0, np.nextafter(512.0, 0), -np.nextafter(512.0, 0), 709.78, 709.79, -708.5, -745.1, -745.2,
         1000.0, -1000.0, 1e308, -1e308, np.inf, -np.inf, np.nan]


def _inputs(per_binade=40_000):
    """Every binade from 2^-60 to 2^10 at random mantissas, both signs, uniform draws over
    [-800, 800] (every table entry thousands of times) and the edges of the main range."""
    rng = np.random.default_rng(0)
    xs = [s * rng.uniform(1, 2, per_binade) * 2.0 ** e for e in range(-60, 11) for s in (1, -1)]
    return np.concatenate(xs + [rng.uniform(-800, 800, 500_000), EDGES, EDGES[::-1]])


def _same(a, b):
    return np.array_equal(a.view(np.int64), b.view(np.int64))


def test_the_table_is_two_to_the_i_over_n():
    tab = LE.TAB
    T = np.array([(tab[2 * i + 1] + (i << 45)) for i in range(LE.N)], np.int64).view(np.float64)
    tail = tab[0::2].view(np.float64)
    assert T[0] == 1.0 and tail[0] == 0.0
    exact = 2.0 ** (np.arange(LE.N) / LE.N)
    assert np.all(np.abs(T - exact) <= np.spacing(exact))  # the nearest double, within an ulp
    assert np.all(np.abs(tail) <= 2.0 ** -53)  # the rest, below half an ulp of 1


@needs_glibc
@pytest.mark.parametrize("c", [1.0, 2.0])
def test_exp_is_the_c_librarys_bit_for_bit(c):
    x = _inputs()
    ref = np.empty_like(x)
    _libm(x, ref, c)
    for f in (_row, _scalar):
        got = np.empty_like(x)
        f(x, got, c)
        assert _same(ref, got), (f.__name__, int((ref.view(np.int64) != got.view(np.int64)).sum()))
    y = x.copy()
    _row(y, y, c)  # in place
    assert _same(ref, y)
    for n in (1, 3, 5, 7, 9, 13, 63, 64, 65):  # rows with a tail after the last whole vector
        got = np.empty(n)
        _row(x[-n:].copy(), got, c)
        assert _same(ref[-n:], got), n


@needs_glibc
@pytest.mark.parametrize("vector_bytes", [32, 64])
def test_either_vector_width_gives_the_same_bits(vector_bytes):
    x = _inputs(per_binade=2_000)
    x = x[: x.size - x.size % 8]  # whole vectors of either width
    ref, got = np.empty_like(x), np.empty_like(x)
    _libm(x, ref, 2.0)
    _blocks(vector_bytes)(x, got, 2.0)
    assert _same(ref, got)


def test_the_host_width_is_the_kernels():
    assert VECTOR_BYTES in (32, 64)
    with pytest.raises(ValueError, match="vector_bytes must be 32 or 64, not 16"):
        LE.make_exp_blocks(16)
