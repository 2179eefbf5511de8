"""The numba fast path against the autograd reference; ER behaviour."""


import numpy as np
import pytest
import torch

from torobo_sim.motion import primitives as P
from torobo_sim.paths import MODELS_DIR
from torobo_sim.pvrnn.checkpoint import load_model
from torobo_sim.pvrnn.fast import FastWindow
from torobo_sim.pvrnn.inference import ErrorRegression, reference_loss_and_grad
from torobo_sim.pvrnn.model import PVRNN, init_weights
from torobo_sim.params import InferenceParams


def make_er(model, window: int = 100, iterations: int = 30, lr: float = 0.03, precision: str = "float64", **kw):
    """An ErrorRegression with these [inference] settings (the study's by default)."""
    return ErrorRegression(model, InferenceParams(window=window, iterations=iterations, lr=lr, precision=precision), **kw)

torch.set_num_threads(1)
SHIPPED = MODELS_DIR / "pfsm_seed0.pt"


def _window(seed, T=40, scale=0.5):
    rng = np.random.default_rng(seed)
    a = rng.normal(0, scale, (T, 12))
    eps = rng.normal(size=(T, 6))
    x = rng.uniform(-0.8, 0.8, (T, 4))
    st = [rng.normal(0, 0.5, 60), np.tanh(rng.normal(0, 0.5, 60)), rng.normal(0, 0.5, 30), np.tanh(rng.normal(0, 0.5, 30))]
    return a, eps, x, st


def _check(model, seed, fast_exp=False):
    """The float64 fast path (libm's exp, or ``_exp64`` where ``fast_exp``) against autograd,
    to the same tolerances: loss rel 1e-10, gradient rtol 1e-8 / atol 1e-10."""
    m = model.double()
    fast = FastWindow(m, 40, fast_exp=fast_exp)
    a, eps, x, st = _window(seed)
    for t0 in (True, False):
        for w in ((1.0, 1.0), (0.01, 0.3)):
            F1, g1 = fast.loss_and_grad(a, eps, x, st, t0, w)
            F2, g2 = reference_loss_and_grad(m, a, eps, x, st, t0, w)
            assert F1 == pytest.approx(F2, rel=1e-10, abs=1e-10)
            np.testing.assert_allclose(g1, g2, rtol=1e-8, atol=1e-10)
            assert np.abs(g2).max() > 1e-3  # the check is not vacuous


@pytest.mark.parametrize("fast_exp", [False, True])
def test_fast_matches_reference_random_weights(fast_exp):
    _check(init_weights(PVRNN(), 7), 0, fast_exp)
    # larger weights: saturating tanh, large KL
    m = init_weights(PVRNN(), 8)
    with torch.no_grad():
        for p in m.parameters():
            p.mul_(3.0)
    _check(m, 1, fast_exp)


@pytest.mark.parametrize("fast_exp", [False, True])
def test_fast_matches_reference_shipped_model(fast_exp):
    model, _ = load_model(SHIPPED)
    _check(model, 2, fast_exp)


def test_polynomial_exp_is_within_two_ulps_of_libm():
    """``_exp64`` (precision = "float64-fastexp") against libm's exp on a million points over its
    range, [-708, 709], and at its edges (docs/fast_path.md, "float64 with a polynomial exp")."""
    import math

    import numba as nb

    from torobo_sim.pvrnn.fast import _exp64

    @nb.njit(error_model="numpy")
    def both(x, poly, libm):
        for i in range(x.size):
            poly[i] = _exp64(x[i])
            libm[i] = math.exp(x[i])

    rng = np.random.default_rng(0)
    x = np.concatenate([rng.uniform(-708.0, 709.0, 300_000), rng.uniform(-20.0, 20.0, 400_000),
                        np.linspace(-0.35, 0.35, 300_001), [-708.0, 709.0, 0.0, -0.0]])
    poly, libm = np.empty_like(x), np.empty_like(x)
    both(x, poly, libm)
    signed = (poly - libm) / np.spacing(libm)
    assert np.abs(signed).max() <= 2.0
    assert abs(signed.mean()) <= 0.05  # no systematic lean: its differences are last-bit noise
    assert 0.1 < (poly != libm).mean() < 0.9  # a numerics of its own, not libm's bits
    edge = np.array([-708.0, -np.inf, -800.0, 709.0, np.inf, 800.0, np.nan])
    out, _ = np.empty_like(edge), np.empty_like(edge)
    both(edge, out, _)
    assert np.all(out[1:3] == out[0]) and np.all(out[4:6] == out[3])  # clamped to the range's ends
    assert np.isnan(out[6])


# float32 against float64 autograd (docs/fast_path.md, "float32"): relative loss, and gradient
# elementwise against its largest magnitude and in norm; measured at most 4e-7 and 4e-6.
F32_LOSS_RTOL, F32_GRAD_TOL = 1e-5, 1e-4


def _scaled(seed, scale):
    m = init_weights(PVRNN(), seed)
    with torch.no_grad():
        for p in m.parameters():
            p.mul_(scale)
    return m


@pytest.mark.parametrize("which", ["random", "random_3x", "shipped"])
def test_float32_path_agrees_with_autograd_within_tolerance(which):
    model = {"random": lambda: init_weights(PVRNN(), 7), "random_3x": lambda: _scaled(8, 3.0),
             "shipped": lambda: load_model(SHIPPED)[0]}[which]().double()
    fast = FastWindow(model, 100, np.float32)
    for T in (40, 100):
        a, eps, x, st = _window(3, T=T)
        for t0 in (True, False):
            for w in ((1.0, 1.0), (0.01, 0.3)):
                F1, g1 = fast.loss_and_grad(a, eps, x, st, t0, w)
                F2, g2 = reference_loss_and_grad(model, a, eps, x, st, t0, w)
                assert g1.dtype == np.float32
                assert abs(F1 / F2 - 1) <= F32_LOSS_RTOL
                assert np.abs(g1 - g2).max() <= F32_GRAD_TOL * np.abs(g2).max()
                assert np.linalg.norm(g1 - g2) <= F32_GRAD_TOL * np.linalg.norm(g2)
                assert np.abs(g1 - g2).max() > 0  # float32 really ran


def _side_by_side(a: dict, b: dict, steps: int = 20) -> list:
    """Two ERs of the shipped model (window 15, 4 iterations; ``a``, ``b``: their other
    settings) on the same observations: [(result a, result b)] per step; the window grows to
    15, then slides."""
    model, _ = load_model(SHIPPED)
    x = P.render_cycles(["A", "B", "C"])
    ea, eb = (make_er(model, window=15, iterations=4, **kw) for kw in (a, b))
    return [(ea.step(x[t], 1.0), eb.step(x[t], 1.0)) for t in range(steps)]


def test_float32_er_follows_float64_er_and_hands_on_float64():
    res = _side_by_side({"precision": "float32"}, {"precision": "float64"})
    np.testing.assert_allclose(res[0][0].prediction, res[0][1].prediction, atol=1e-6)  # one step: rounding only
    r32, r64 = res[-1]
    for f in ("prediction", "recon_window", "kl", "d_l1", "d_l2"):
        assert getattr(r32, f).dtype == np.float64
    # Adam's first steps move each A by ~lr along its gradient's sign, so near-zero gradients
    # that round differently send the two apart at the 1e-3 level (docs/fast_path.md): close, not equal
    np.testing.assert_allclose(r32.prediction, r64.prediction, atol=2e-2)
    assert r32.free_energy_after == pytest.approx(r64.free_energy_after, rel=2e-2)
    assert not np.array_equal(r32.d_l1, r64.d_l1)


def test_fastexp_er_follows_float64_er_closely_and_is_not_it():
    """float64-fastexp ER against the reference's for 20 steps: exp's last bits differ, so the
    two are close (far closer than float32's) and not equal."""
    res = _side_by_side({"precision": "float64-fastexp"}, {"precision": "float64"})
    np.testing.assert_allclose(res[0][0].prediction, res[0][1].prediction, atol=1e-12)
    rf, r64 = res[-1]
    np.testing.assert_allclose(rf.prediction, r64.prediction, atol=1e-6)
    assert rf.free_energy_after == pytest.approx(r64.free_energy_after, rel=1e-6)
    assert not np.array_equal(rf.d_l1, r64.d_l1)


def test_fast_gradient_is_a_gradient():
    """Finite differences of the fast loss agree with the fast gradient (independent of torch)."""
    m = init_weights(PVRNN(), 3).double()
    fast = FastWindow(m, 40)
    a, eps, x, st = _window(4, T=15)
    _, g = fast.loss_and_grad(a, eps, x, st, True, (0.5, 0.5))
    rng = np.random.default_rng(0)
    for _ in range(5):
        i, j = rng.integers(15), rng.integers(12)
        ap, am = a.copy(), a.copy()
        ap[i, j] += 1e-6; am[i, j] -= 1e-6
        fd = (fast.loss(ap, eps, x, st, True, (0.5, 0.5)) - fast.loss(am, eps, x, st, True, (0.5, 0.5))) / 2e-6
        assert fd == pytest.approx(g[i, j], rel=1e-4, abs=1e-6)


def test_er_backends_agree_for_a_few_steps():
    r1, r2 = _side_by_side({"backend": "fast"}, {"backend": "reference"})[-1]
    assert r1.free_energy_after == pytest.approx(r2.free_energy_after, rel=1e-5)
    np.testing.assert_allclose(r1.prediction, r2.prediction, atol=1e-5)
    np.testing.assert_allclose(r1.d_l1, r2.d_l1, atol=1e-5)


def test_er_lowers_window_free_energy_and_result_shapes():
    model, _ = load_model(SHIPPED)
    x = P.render_cycles(["A", "A", "B", "B", "C", "C", "D"])
    er = make_er(model, window=100, iterations=10, n_predict=3, seed=0)
    for t in range(120):
        r = er.step(x[t], 0.01 if t > 60 else 1.0)
        assert r.free_energy_after < r.free_energy_before + 1e-12
    assert r.recon_window.shape == (100, 4) and r.prediction.shape == (3, 4)
    assert r.kl.shape == (2,) and r.kl_window.shape == (2,) and r.d_l1.shape == (60,) and r.d_l2.shape == (30,)
    assert r.recon_error == pytest.approx(float(((x[119] - r.recon_window[-1]) ** 2).sum()))
    assert r.recon_error_avg == pytest.approx(float(((x[20:120] - r.recon_window) ** 2).sum(1).mean()))


def test_lower_w_fits_perturbation_better_with_more_kl():
    """A human imposes primitive C after A cycles (A -> C is forbidden by the PFSM)."""
    model, _ = load_model(SHIPPED)
    x = P.render_cycles(["A"] * 5 + ["C"] * 2)
    out = {}
    for w in (1.0, 0.01):
        er = make_er(model, iterations=20, seed=0)
        res = [er.step(x[t], w) for t in range(len(x))]
        out[w] = (np.mean([r.recon_error for r in res[100:]]), np.mean([r.kl.sum() for r in res[100:]]))
    assert out[0.01][0] < out[1.0][0]
    assert out[0.01][1] > out[1.0][1]


def test_er_rejects_bad_input():
    from torobo_sim.errors import UserError

    model, _ = load_model(SHIPPED)
    with pytest.raises(UserError):
        make_er(model, backend="gpu")
    with pytest.raises(UserError, match="precision = 'float16'"):
        make_er(model, precision="float16")
    with pytest.raises(UserError, match="float64 only"):
        make_er(model, backend="reference", precision="float32")
    er = make_er(model)
    with pytest.raises(UserError):
        er.step(np.array([0.0, np.nan, 0.0, 0.0]), 1.0)


@pytest.mark.parametrize("dtype", [np.float64, np.float32])
def test_weights_and_buffers_start_on_cache_lines(dtype):
    """Every array of the kernels' weights and buffers starts on an ALIGN-byte boundary (numpy
    alone promises 16), in the shapes, values and dtypes from_model and allocate give."""
    from torobo_sim.pvrnn import fast

    model, _ = load_model(MODELS_DIR / "pfsm_seed0.pt")
    fw = FastWindow(model.double(), 40, dtype)
    arrays = [a for lw in fw.fw.layers for a in lw if isinstance(a, np.ndarray)]
    arrays += [a for a in fw.fw if isinstance(a, np.ndarray)]
    arrays += [a for lb in fw.buf.layers for a in lb] + [a for a in fw.buf if isinstance(a, np.ndarray)]
    assert len(arrays) > 30
    misaligned = [a.shape for a in arrays if a.ctypes.data % fast.ALIGN]
    assert not misaligned
    assert all(a.flags.c_contiguous for a in arrays)
    ref = fast.Weights.from_model(model.double(), dtype, compact=fw.fw.storage is not dtype)  # as the probe chose
    W = fw.fw.layers[0].WT
    assert W.dtype == ref.layers[0].WT.dtype and np.array_equal(W, ref.layers[0].WT)
    z = fast._aligned_zeros((3, 5), np.float32)
    assert z.shape == (3, 5) and z.dtype == np.float32 and not z.any() and z.ctypes.data % fast.ALIGN == 0
