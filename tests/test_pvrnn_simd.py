"""The fast path's vector matrix-vector product (pvrnn/simd.py) and the float32 storage of a
float32-valued model's weights: both must leave every result bit for bit as before."""

import copy

import numba as nb
import numpy as np
import pytest
import torch

from torobo_sim.paths import MODELS_DIR
from torobo_sim.pvrnn import fast as K
from torobo_sim.pvrnn.checkpoint import load_model
from torobo_sim.pvrnn import simd

SHIPPED = MODELS_DIR / "pfsm_seed0.pt"


@nb.njit(cache=False, fastmath=False, error_model="numpy")
def _loop(v, M, out, n_in, n_out):
    """The plain loop acc_vec_mat replaced: four rows per pass, then one at a time."""
    j = 0
    while j + 4 <= n_in:
        v0 = v[j]; v1 = v[j + 1]; v2 = v[j + 2]; v3 = v[j + 3]
        for i in range(n_out):
            out[i] += M[j, i] * v0 + M[j + 1, i] * v1 + M[j + 2, i] * v2 + M[j + 3, i] * v3
        j += 4
    while j < n_in:
        v0 = v[j]
        for i in range(n_out):
            out[i] += M[j, i] * v0
        j += 1


def _product(vector_bytes):
    acc_vec_mat = simd.make_acc_vec_mat(vector_bytes)

    @nb.njit(cache=False, fastmath=False, error_model="numpy")
    def product(v, M, out, n_in, n_out):
        acc_vec_mat(v, M, out, n_in, n_out)
    return product


# both widths on every machine (LLVM splits a vector wider than the CPU's registers, lane for
# lane), and the one this machine's kernels use
WIDTHS = {32: _product(32), 64: _product(64)}
_simd = WIDTHS[simd.VECTOR_BYTES]


# (inputs used, outputs used, rows of M, columns of M): the kernels' padded shapes, a tail past
# the last whole block of 32, fewer than four inputs, fewer outputs than one block, none at all,
# wide blocks (8 vectors) followed by narrower blocks and a tail, at either vector width
SHAPES = [(92, 64, 92, 64), (94, 32, 94, 32), (60, 96, 60, 96), (93, 40, 95, 45), (3, 37, 4, 37), (1, 5, 1, 8),
          (0, 32, 2, 32), (7, 0, 7, 32), (20, 136, 20, 136)]


@pytest.mark.parametrize("vector_bytes", sorted(WIDTHS))
@pytest.mark.parametrize("dtype, storage", [(np.float64, np.float64), (np.float32, np.float32), (np.float64, np.float32)])
def test_acc_vec_mat_is_the_plain_loop_to_the_bit(dtype, storage, vector_bytes):
    rng = np.random.default_rng(0)
    for n_in, n_out, rows, cols in SHAPES:
        v = rng.normal(size=max(rows, 1)).astype(dtype)
        M = rng.normal(size=(rows, cols)).astype(storage)
        out = rng.normal(size=cols).astype(dtype)
        ref, got = out.copy(), out.copy()
        _loop(v, M.astype(dtype), ref, n_in, n_out)  # float32 storage widened beforehand: exact
        WIDTHS[vector_bytes](v, M, got, n_in, n_out)
        assert np.array_equal(ref, got), (n_in, n_out, dtype, storage)
        assert np.array_equal(got[n_out:], out[n_out:])  # nothing past n_out is touched


def test_the_kernels_vectors_are_the_cpus_widest(monkeypatch):
    assert simd.VECTOR_BYTES == simd.host_vector_bytes() in (32, 64)
    monkeypatch.setattr(nb.config, "CPU_NAME", None)
    monkeypatch.setattr(nb.config, "CPU_FEATURES", "+avx,+avx2,+fma,+avx512f")
    assert simd.host_vector_bytes() == 64
    monkeypatch.setattr(nb.config, "CPU_FEATURES", "+avx,+avx2,+fma,-avx512f")
    assert simd.host_vector_bytes() == 32
    monkeypatch.setattr(nb.config, "CPU_NAME", "generic")  # a target named without its features
    monkeypatch.setattr(nb.config, "CPU_FEATURES", None)
    assert simd.host_vector_bytes() == 32
    with pytest.raises(ValueError, match="vector_bytes must be 32 or 64, not 16"):
        simd.make_acc_vec_mat(16)


def test_acc_vec_mat_refuses_what_it_cannot_compute():
    v = np.ones(4); M = np.ones((4, 32)); out = np.zeros(32)
    with pytest.raises(nb.core.errors.TypingError):
        _simd(v.astype(np.float32), M, out, 4, 32)  # mixed v and out
    with pytest.raises(nb.core.errors.TypingError):
        _simd(v, np.asfortranarray(M), out, 4, 32)  # not C-contiguous


def _er_outputs(window, steps=5):
    rng = np.random.default_rng(1)
    a = rng.normal(0, 0.3, (100, 12)); eps = rng.normal(size=(100, 6))
    x = rng.uniform(-0.8, 0.8, (100, 4))
    st = [rng.normal(0, 0.3, 60), np.tanh(rng.normal(0, 0.3, 60)), rng.normal(0, 0.3, 30), np.tanh(rng.normal(0, 0.3, 30))]
    out = []
    for k in range(steps):
        F = window.optimise(a, eps, x, st, k == 0, (1.0, 0.5), 10, 0.03)
        out += [np.array(F), a.copy(), window.buf.xb[:100].copy()]
    return out


def test_float32_storage_of_a_float32_valued_model_gives_the_same_bits():
    model, _ = load_model(SHIPPED)
    m64 = copy.deepcopy(model).double()
    compact = K.FastWindow(m64, 100)
    compact.fw = K.Weights.from_model(m64, np.float64, compact=True)
    assert compact.fw.storage is np.float32 and compact.fw.dtype is np.float64
    full = K.FastWindow(m64, 100)
    full.fw = K.Weights.from_model(m64, np.float64, compact=False)
    assert full.fw.storage is np.float64
    for x, y in zip(_er_outputs(compact), _er_outputs(full)):
        assert np.array_equal(x, y)


def test_fast_window_stores_the_weights_as_the_probe_finds_faster(monkeypatch):
    model, _ = load_model(SHIPPED)
    m64 = copy.deepcopy(model).double()
    for faster, storage in ((True, np.float32), (False, np.float64)):
        monkeypatch.setattr(K, "compact_is_faster", lambda *a, faster=faster, **k: faster)
        window = K.FastWindow(m64, 100)
        assert window.fw.storage is storage and window.fw.dtype is np.float64
        window.load_model(m64)
        assert window.fw.storage is storage
    monkeypatch.undo()
    monkeypatch.setattr(K, "_STORAGE", {})
    ratio = K.storage_ratio(m64)  # measured on this core: either storage may win, once per process
    assert ratio > 0 and list(K._STORAGE.values()) == [ratio]
    monkeypatch.setattr(K, "_recurrence_products", None)  # a second question measures nothing
    assert K.storage_ratio(m64) == ratio
    for r, compact in ((K.STORAGE_MARGIN - 0.01, False), (K.STORAGE_MARGIN, True), (1.2, True)):
        K._STORAGE[repr(m64.config)] = r
        assert K.compact_is_faster(m64) is compact
    assert K.FastWindow(copy.deepcopy(model), 100, np.float32).fw.storage is np.float32  # float32 arithmetic: no probe


def test_weights_that_are_not_float32_values_stay_float64():
    model, _ = load_model(SHIPPED)
    m64 = copy.deepcopy(model).double()
    with torch.no_grad():
        m64.w_out.weight.add_(1e-12)  # e.g. after online adaptation in float64
    assert K.FastWindow(m64, 100).fw.storage is np.float64


def test_a_batch_of_mixed_storage_gives_each_problem_its_own_result():
    model, _ = load_model(SHIPPED)
    m64 = copy.deepcopy(model).double()
    adapted = copy.deepcopy(m64)
    with torch.no_grad():
        adapted.w_out.weight.add_(1e-12)
    rng = np.random.default_rng(2)
    def problem():
        return (rng.normal(0, 0.3, (100, 12)), rng.normal(size=(100, 6)), rng.uniform(-0.8, 0.8, (100, 4)),
                [np.zeros(60), np.zeros(60), np.zeros(30), np.zeros(30)], False, (1.0, 1.0))
    probs = [problem(), problem()]
    alone = [copy.deepcopy(p) for p in probs]
    windows = [K.FastWindow(m64, 100), K.FastWindow(adapted, 100)]
    windows[0].fw = K.Weights.from_model(m64, np.float64, compact=True)
    assert [w.fw.storage for w in windows] == [np.float32, np.float64]
    F = K.optimise_batch(windows, probs, 10, [0.03, 0.03])
    F_alone = [K.FastWindow(m, 100).optimise(*p, 10, 0.03) for m, p in zip((m64, adapted), alone)]
    assert np.array_equal(F, np.array(F_alone))
    for p, q in zip(probs, alone):
        assert np.array_equal(p[0], q[0])
