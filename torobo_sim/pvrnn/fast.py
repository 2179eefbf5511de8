"""Fast error-regression kernels: numba, hand-written forward and reverse-mode backward over a
window, gradients w.r.t. the window's A only (weights frozen), preallocated buffers; generic in
the float type: float64 (the reference numerics) or float32 (``Weights.from_model(model, dtype)``,
docs/fast_path.md, "float32"), every constant taken in the type of the arrays it meets; and in
float64 in the exp they call: the C library's, bit for bit (the reference; ``pvrnn/libm_exp.py``
computes it in vector registers where a loop allows) or the vectorising polynomial ``_exp64``
(``Weights.ex``, docs/fast_path.md, "float64 with a polynomial exp").

The maths is exactly ``model.py``: the same equations with the same operations in the same
order, so the two agree to rounding (``tests/test_pvrnn_fast.py`` checks loss and gradients
against the autograd reference). ``_forward`` is ``PVRNN.forward`` block by block: posterior
and z for all steps (they do not depend on the state), the state recurrence, then priors, KL
and outputs for all steps; each block is one kernel named after the ``model.py`` function it
mirrors. ``_backward`` runs the same blocks in reverse.

Layout:

- ``Weights`` (one ``Layer`` per layer, index 0 bottom, 1 top, and the output weights),
  ``Buffers`` (one ``LayerBuffers`` per layer, the window's outputs, Adam's state) and
  ``Window`` (one call's inputs) group the arrays; the kernels loop over the layers, except
  the state recurrence (forward and backward), which is written out for model.py's two
  layers like ``PVRNN._fused_updates``: a loop over layers inside the time loop, or one
  helper call per layer and step, costs 1.1x-3x (numba reference-counts the arrays each time).
- A window's adaptive variables are one array ``a`` (T, 2*Z1 + 2*Z2), columns
  [A_mu^1 | A_sigma^1 | A_mu^2 | A_sigma^2]; ``eps`` (T, Z1 + Z2) the fixed reparameterisation
  noise [eps^1 | eps^2]; the gradient has ``a``'s layout.
- Matrix-vector products accumulate over the input rows, never reducing within a vector: one
  step's product is ``_acc_vec_mat`` (``pvrnn/simd.py``: its outputs held in vector registers;
  forward with the transposed weights, backward with the weights as they are), the products of
  all steps at once ``_acc_mat_T`` (the innermost loop over the steps, which LLVM vectorises
  without fastmath).
- Every array of ``Weights`` and ``Buffers`` starts on a cache line (``ALIGN``), and so does
  every padded row: no vector load of a row straddles two lines.
- ``FastWindow`` may store a float32-valued model's weight matrices in float32 under float64
  arithmetic (``Weights.from_model``'s ``compact``): every element is widened as it is read, so
  the results are those of float64 storage, bit for bit. Which storage runs faster depends on
  the core, so it is measured (``compact_is_faster``).
"""

from __future__ import annotations

import math
import time
from typing import NamedTuple

import numba as nb
import numpy as np
from numba import types
from numba.extending import overload

from torobo_sim import kernel_cache
from torobo_sim.pvrnn import libm_exp
from torobo_sim.pvrnn.simd import acc_vec_mat as _acc_vec_mat  # out += v @ M, outputs in registers
from torobo_sim.pvrnn.simd import bitcast as _bitcast  # a float's IEEE bits and back

NJ = dict(cache=True, fastmath=False, nogil=True, boundscheck=False, error_model="numpy")
INLINE = dict(cache=True, fastmath=False, inline="always", error_model="numpy")


# ---------------------------------------------------------------- the arrays

PAD = 32  # the matrix-vector loops' output lengths are padded to a multiple of this, so that LLVM's
# vectorised loop (8 float32 or 4 float64 lanes, 4 interleaved) covers them whole; the padded
# outputs are zeros (the real ones get the same operations: the same bits)


ALIGN = 64  # bytes: every array of Weights and Buffers starts on a cache line (numpy only promises
# 16), so that a padded row (a multiple of PAD elements) starts on one too and no vector load of it
# straddles two lines; the same values at other addresses, so the same bits (docs/fast_path.md)


def _aligned_zeros(shape, dtype) -> np.ndarray:
    """Zeros of ``shape`` and ``dtype``, C-contiguous, the data starting on an ALIGN-byte boundary
    (a view into a slightly larger byte buffer)."""
    dtype = np.dtype(dtype)
    nbytes = int(np.prod(shape, dtype=np.int64)) * dtype.itemsize
    raw = np.zeros(nbytes + ALIGN, np.uint8)
    start = -raw.ctypes.data % ALIGN
    return raw[start:start + nbytes].view(dtype).reshape(shape)


def _aligned(a: np.ndarray) -> np.ndarray:
    """A copy of ``a`` in ``_aligned_zeros``' layout."""
    out = _aligned_zeros(a.shape, a.dtype)
    out[...] = a
    return out


def _padded(M: np.ndarray) -> np.ndarray:
    """M with zero columns appended up to a multiple of PAD."""
    n = -(-M.shape[1] // PAD) * PAD
    out = _aligned_zeros((M.shape[0], n), M.dtype)
    out[:, :M.shape[1]] = M
    return out



class LibmExp(NamedTuple):
    """The kernels' exp is the C library's ``exp`` in float64, bit for bit (``libm_exp``): the
    reference numerics."""


class PolyExp(NamedTuple):
    """The kernels' exp is ``_exp64`` in float64: a polynomial whose loops vectorise."""


# The exp a ``Weights`` carries (its ``ex``). Two classes, so that numba compiles one
# specialisation of every kernel for each: the choice is made at compile time, not per call,
# and the reference computes what it did before the choice existed, bit for bit.
LIBM, POLY = LibmExp(), PolyExp()


class Layer(NamedTuple):
    """One layer's frozen weights in the fast path's layout (float64 or float32, contiguous)."""

    W: np.ndarray   # (D, D + Z + D_other) drive from [d_{t-1} | z_t | d^other_{t-1}]: w_dd | w_zd | w_top_down (w_bottom_up)
    WT: np.ndarray  # W transposed, its columns padded with zeros to a multiple of PAD (the kernels' layout)
    Wp: np.ndarray  # W, its columns padded the same way
    b: np.ndarray   # (D,) b^l_h (w_dd's bias)
    P: np.ndarray   # (2Z, D) prior weights, rows [mu (Z) | log sigma (Z)]: prior_mu ; prior_sigma
    Pp: np.ndarray  # P, its columns padded to a multiple of PAD
    PT: np.ndarray  # P transposed
    p: np.ndarray   # (2Z,) prior biases
    tau: float
    a0: int         # first column of this layer's [A_mu | A_sigma] in ``a``
    e0: int         # first column of this layer's eps in ``eps``


class Weights(NamedTuple):
    """A model's frozen weights: ``layers`` (bottom, top) and the output from the bottom layer."""

    layers: tuple
    Wo: np.ndarray   # (O, D1) w_out
    Wop: np.ndarray  # Wo, its columns padded to a multiple of PAD
    WoT: np.ndarray
    bo: np.ndarray   # (O,)
    ex: object       # which exp the float64 kernels call: LIBM (the reference) or POLY (``_exp64``)

    @classmethod
    def from_model(cls, model, dtype=np.float64, compact: bool = False, fast_exp: bool = False) -> "Weights":
        """The model's weights for kernels computing in ``dtype``. ``fast_exp``: float64 kernels
        take exp from ``_exp64`` instead of libm (``precision = "float64-fastexp"``; float32 has
        its own exp either way). ``compact``: where ``dtype`` is
        float64 and every weight is a float32 value (the shipped models are trained and saved in
        float32), the weight matrices are stored in float32 (biases and tau stay in ``dtype``).
        The kernels widen each element to float64 as they read it, which is exact, so every result
        is bit for bit that of float64 storage, with half the bytes to load and a widening per
        element (which is faster depends on the core: ``compact_is_faster``)."""
        storage = np.float32 if compact and dtype == np.float64 and _float32_valued(model) else dtype

        def n(t, as_=dtype):
            return t.detach().cpu().double().numpy().astype(as_)
        c = model.config
        others = (model.w_top_down, model.w_bottom_up)  # into the bottom from the top, into the top from the bottom
        layers, a0, e0 = [], 0, 0
        for l, Z in enumerate(c.z_sizes):  # each kept array copied once, onto a cache line (_aligned, _padded)
            W = np.concatenate([n(model.w_dd[l].weight, storage), n(model.w_zd[l].weight, storage),
                                n(others[l].weight, storage)], 1)
            P = np.concatenate([n(model.prior_mu[l].weight, storage), n(model.prior_sigma[l].weight, storage)], 0)
            p = np.concatenate([n(model.prior_mu[l].bias), n(model.prior_sigma[l].bias)])
            layers.append(Layer(_aligned(W), _padded(W.T), _padded(W), _aligned(n(model.w_dd[l].bias)), _aligned(P),
                                _padded(P), _aligned(P.T), _aligned(p), dtype(c.taus[l]), a0, e0))
            a0, e0 = a0 + 2 * Z, e0 + Z
        Wo = n(model.w_out.weight, storage)
        return cls(tuple(layers), _aligned(Wo), _padded(Wo), _aligned(Wo.T), _aligned(n(model.w_out.bias)),
                   POLY if fast_exp else LIBM)

    @property
    def dtype(self):
        """The kernels' arithmetic type."""
        return self.bo.dtype.type

    @property
    def fast_exp(self) -> bool:
        """Whether the float64 kernels call ``_exp64`` (True) or libm's exp (False)."""
        return isinstance(self.ex, PolyExp)

    @property
    def storage(self):
        """The weight matrices' type: ``dtype``, or float32 under ``compact`` storage."""
        return self.Wo.dtype.type

    @property
    def O(self) -> int:  # noqa: E743 - the output size, as in the kernels
        return self.bo.shape[0]


def _float32_valued(model) -> bool:
    """Whether every weight of ``model`` is exactly a float32 value."""
    for p in model.parameters():
        v = p.detach().cpu().double().numpy()
        if not np.array_equal(v.astype(np.float32).astype(np.float64), v):
            return False
    return True


class LayerBuffers(NamedTuple):
    """One layer's values over the window, one row per step."""

    h: np.ndarray    # (T_max, Dp): D padded to a multiple of PAD, the padding 0 (tanh's loop covers it whole)
    d: np.ndarray    # (T_max, Dp)
    z: np.ndarray    # (T_max, Z)
    po: np.ndarray   # (T_max, 2Z) posterior [mu_q | sigma_q]
    pr: np.ndarray   # (T_max, 2Z) prior [mu_p | sigma_p]
    lsp: np.ndarray  # (T_max, Z) log sigma_p (the pre-activation)
    gz: np.ndarray   # (T_max, Z) dF/dz
    gp: np.ndarray   # (T_max, 2Z) dF/d(prior pre-activations)
    dT: np.ndarray   # (D, T_max + 1) d transposed, column 0 the state before the window, t + 1 step t
    prT: np.ndarray  # (2Z, T_max) the prior's pre-activations, transposed (then mu_p, sigma_p: tanh and exp in place)
    poT: np.ndarray  # (2Z, T_max) the posterior's [mu_q | sigma_q], transposed (tanh and exp of A's columns, a row at a time)


class Buffers(NamedTuple):
    """Preallocated buffers for windows of up to ``T_max`` steps."""

    layers: tuple
    xb: np.ndarray    # (T_max, O) X_bar
    rec: np.ndarray   # (T_max,) ||X - X_bar||^2
    kl: np.ndarray    # (T_max, 2) raw KL per layer
    yT: np.ndarray    # (O, T_max) the output's pre-activation, transposed
    gy: np.ndarray    # (T_max, O) dF/d(output pre-activation)
    g: np.ndarray     # (T_max, n_a) dF/da
    m: np.ndarray     # (T_max, n_a) Adam's moments
    v: np.ndarray
    best: np.ndarray  # (T_max, n_a) the best A seen
    rec0: np.ndarray  # (T_max,) rec of the first pass (the initial A), for E_r before ER
    recw: np.ndarray  # (T_max,) sum_i pi_i (X - X_bar)_i^2: F's reconstruction term (= rec with pi = 1)

    @classmethod
    def allocate(cls, fw: Weights, T_max: int) -> "Buffers":
        f = lambda *s: _aligned_zeros(s, fw.dtype)  # noqa: E731
        layers = []
        for lw in fw.layers:
            D, Z = lw.b.shape[0], lw.p.shape[0] // 2
            Dp = lw.WT.shape[1]
            layers.append(LayerBuffers(f(T_max, Dp), f(T_max, Dp), f(T_max, Z), f(T_max, 2 * Z), f(T_max, 2 * Z),
                                       f(T_max, Z), f(T_max, Z), f(T_max, 2 * Z), f(D, T_max + 1), f(2 * Z, T_max),
                                       f(2 * Z, T_max)))
        n_a = sum(lw.p.shape[0] for lw in fw.layers)
        return cls(tuple(layers), f(T_max, fw.O), f(T_max), f(T_max, len(layers)), f(fw.O, T_max), f(T_max, fw.O),
                   f(T_max, n_a), f(T_max, n_a), f(T_max, n_a), f(T_max, n_a), f(T_max), f(T_max))


class Window(NamedTuple):
    """One call's inputs: the window's A (updated in place by ``_optimise``), eps and X (T rows),
    the state before its first step per layer, whether that step is the true t = 0, and w."""

    a: np.ndarray
    eps: np.ndarray
    x: np.ndarray
    T: int
    h0: tuple  # (D_l,) per layer
    d0: tuple
    t0: bool
    w: tuple   # meta-prior per layer
    pw: np.ndarray  # (O,) per-joint weights pi of F's reconstruction term (pvrnn/precision.py; ones: the study's F)


def make_window(a, eps, x, state0, t0, w, dtype=np.float64, pw=None) -> Window:
    """``state0`` = (h, d) of each layer in turn, (h1, d1, h2, d2) as in inference.py; ``w`` one
    meta-prior per layer; ``pw`` the joint precisions (None: ones, the study's F, to the bit);
    all in ``dtype`` (``a`` is updated in place only if it already is)."""
    c = lambda v: np.ascontiguousarray(v, dtype=dtype)  # noqa: E731
    s = [c(v) for v in state0]
    pw = np.ones(np.shape(x)[1], dtype) if pw is None else c(pw)
    return Window(c(a), c(eps), c(x), len(x), tuple(s[0::2]), tuple(s[1::2]), bool(t0), tuple(dtype(v) for v in w),
                  pw)


def _hand_back(a, win: Window) -> None:
    """The optimised A into the caller's ``a`` where the window worked on a copy of it (another
    dtype); in float64 the window's A is ``a`` itself, updated in place already."""
    if win.a is not a:
        a[:] = win.a


# ---------------------------------------------------------------- helpers




_F = np.float32
_LOG2E, _LN2_HI, _LN2_LO = _F(1.4426950408889634), _F(0.693359375), _F(-2.12194440e-4)
_EXP_LO, _EXP_HI = _F(-87.0), _F(88.0)
_TAYLOR = tuple(_F(1.0 / math.factorial(k)) for k in range(8))


@nb.njit(**INLINE)
def _exp32(x):
    """exp(x) in float32 without a libm call, so that loops over it vectorise:
    exp(x) = 2^n exp(r), n = round(x log2 e), r = x - n ln 2 (ln 2 in two parts, Cody-Waite),
    exp(r) by its Taylor series to r^7 (|r| <= ln2 / 2: truncation < 3e-9 relative), 2^n built
    from its exponent bits. x is clamped to [-87, 88] (the normal float32 range); over it the
    relative error is at most 1e-7, under one float32 ulp (measured on 3 million points)."""
    x = min(max(x, _EXP_LO), _EXP_HI)
    n = np.floor(x * _LOG2E + _F(0.5))
    r = x - n * _LN2_HI - n * _LN2_LO
    c = _TAYLOR
    p = c[0] + r * (c[1] + r * (c[2] + r * (c[3] + r * (c[4] + r * (c[5] + r * (c[6] + r * c[7]))))))
    return p * _bitcast(np.int32((np.int32(n) + np.int32(127)) << np.int32(23)))


_LOG2E_64, _LN2_HI_64, _LN2_LO_64 = 1.4426950408889634, 6.93147180369123816490e-01, 1.90821492927058770002e-10
_SHIFTER = 6755399441055744.0  # 1.5 * 2^52: adding it rounds to an integer held in the low mantissa bits
_SHIFTER_BITS = np.int64(np.array([_SHIFTER]).view(np.int64)[0])
_EXP64_LO, _EXP64_HI = -708.0, 709.0
_C = tuple(1.0 / math.factorial(k) for k in range(14))


@nb.njit(**INLINE)
def _exp64(x):
    """exp(x) in float64 without a libm call, so that loops over it vectorise (``precision =
    "float64-fastexp"``):

        exp(x) = 2^n exp(r),  n = round(x log2 e),  r = x - n ln 2   (ln 2 in two parts, Cody-Waite)

    exp(r) by its Taylor series to r^13 (|r| <= ln2 / 2: truncation < 5e-18 relative) in
    Estrin's scheme (pairs, then r^2, r^4, r^8: four dependent steps, where Horner's takes
    thirteen); n by the 1.5 * 2^52 shift, so that no float-to-integer conversion is needed; 2^n
    built from its exponent bits. x is clamped to [-708, 709] (2^n stays a normal number): below
    it libm's exp is subnormal or 0 and this is exp(-708) (~3e-308), above it libm's overflows
    to inf and this is exp(709) (~8e307); tanh and sigma are the same either way. Against libm's
    exp it is within 2 float64 ulps and leans neither way (``tests/test_pvrnn_fast.py`` checks
    both on a million points), and it is not bit for bit libm's: a different numerics from the
    reference."""
    x = min(max(x, _EXP64_LO), _EXP64_HI)
    t = x * _LOG2E_64 + _SHIFTER
    n = t - _SHIFTER
    k = _bitcast(t) - _SHIFTER_BITS
    r = (x - n * _LN2_HI_64) - n * _LN2_LO_64
    c = _C
    r2 = r * r
    r4 = r2 * r2
    q0 = (c[0] + c[1] * r) + r2 * (c[2] + c[3] * r)
    q1 = (c[4] + c[5] * r) + r2 * (c[6] + c[7] * r)
    q2 = (c[8] + c[9] * r) + r2 * (c[10] + c[11] * r)
    q3 = c[12] + c[13] * r
    p = (q0 + r4 * q1) + (r4 * r4) * (q2 + r4 * q3)
    return p * _bitcast((k + np.int64(1023)) << np.int64(52))


def _exp(x, ex):
    """exp in x's precision: for float64 the C library's, bit for bit (``ex`` LIBM, the reference
    numerics: ``libm_exp.exp``) or ``_exp64`` (``ex`` POLY); ``_exp32`` for float32
    whatever ``ex``."""
    return math.exp(x)


def _poly(ex) -> bool:
    return isinstance(ex, types.BaseNamedTuple) and ex.instance_class is PolyExp


@overload(_exp, inline="always")
def _exp_impl(x, ex):
    if x == types.float32:
        return lambda x, ex: _exp32(x)
    if _poly(ex):
        return lambda x, ex: _exp64(x)
    return lambda x, ex: libm_exp.exp(x)


@nb.njit(**INLINE)
def _tanh(x, one, ex):
    """tanh(x) = 1 - 2 / (1 + exp(2x)): one exp (~3x cheaper than libm tanh), exact to ~1e-16
    absolute in float64 (~1e-7 in float32), saturates correctly (exp -> inf gives 1, -> 0 gives -1).
    ``one`` is 1 in x's type; ``ex`` which exp (``_exp``)."""
    two = one + one
    return one - two / (one + _exp(two * x, ex))


def _tanh_row(h, d, n, one, ex):
    """d[:n] = tanh(h[:n]) (``d`` may be ``h``), each element ``_tanh``'s operations: one loop of
    its own, so that it vectorises where exp does; for float64 with the C library's exp (LIBM),
    the row's exps first (``libm_exp.exp_row``, in vector registers) and then the rest of tanh
    (a loop that vectorises), the same operations on the same values."""
    for i in range(n):
        d[i] = _tanh(h[i], one, ex)


@overload(_tanh_row, inline="always")
def _tanh_row_impl(h, d, n, one, ex):
    if isinstance(h, types.Array) and h.dtype == types.float64 and not _poly(ex):
        def rows(h, d, n, one, ex):
            two = one + one
            libm_exp.exp_row(h, d, n, two)  # d = exp(2 h)
            for i in range(n):
                d[i] = one - two / (one + d[i])
        return rows

    def elementwise(h, d, n, one, ex):
        for i in range(n):
            d[i] = _tanh(h[i], one, ex)
    return elementwise


def _exp_row(x, out, n, one, ex):
    """out[:n] = exp(x[:n]) (``out`` may be ``x``), each element ``_exp``'s value: for float64
    with the C library's exp (LIBM), ``libm_exp.exp_row`` (in vector registers; exp(1 x) is
    exp(x), the product by 1 being exact), else one element at a time."""
    for i in range(n):
        out[i] = _exp(x[i], ex)


@overload(_exp_row, inline="always")
def _exp_row_impl(x, out, n, one, ex):
    if isinstance(x, types.Array) and x.dtype == types.float64 and not _poly(ex):
        def rows(x, out, n, one, ex):
            libm_exp.exp_row(x, out, n, one)
        return rows

    def elementwise(x, out, n, one, ex):
        for i in range(n):
            out[i] = _exp(x[i], ex)
    return elementwise


@nb.njit(**INLINE)
def _acc_mat_T(M, vT, outT, n_in, n_out, c0, T):
    """outT[:n_out, t] += v_t[:n_in] @ M[:n_in, :n_out] for t < T, v_t = vT[:, c0 + t]: ``_acc_vec_mat``
    of T vectors at once with the same operations per element in the same order (so the same
    bits), the innermost loop over t (which vectorises however small n_out is)."""
    j = 0
    while j + 4 <= n_in:
        for i in range(n_out):
            m0 = M[j, i]; m1 = M[j + 1, i]; m2 = M[j + 2, i]; m3 = M[j + 3, i]
            o = outT[i]; v0 = vT[j]; v1 = vT[j + 1]; v2 = vT[j + 2]; v3 = vT[j + 3]
            for t in range(T):
                o[t] += m0 * v0[c0 + t] + m1 * v1[c0 + t] + m2 * v2[c0 + t] + m3 * v3[c0 + t]
        j += 4
    while j < n_in:
        for i in range(n_out):
            m0 = M[j, i]; o = outT[i]; v0 = vT[j]
            for t in range(T):
                o[t] += m0 * v0[c0 + t]
        j += 1


# ---------------------------------------------------------------- forward: PVRNN.forward's blocks


@nb.njit(**INLINE)
def _posterior_sample_z(lw, lb, a, eps, T, ex):
    """model.posterior and model.sample_z of one layer for steps 0..T-1:
    mu_q = tanh(A_mu),  sigma_q = exp(A_sigma),  z = mu_q + sigma_q eps."""
    Z = lb.z.shape[1]; a0 = lw.a0; e0 = lw.e0
    po = lb.po; poT = lb.poT; z = lb.z; one = z.dtype.type(1.0)
    for t in range(T):  # A's columns as rows, so that tanh and exp run a row at a time
        for i in range(2 * Z):
            poT[i, t] = a[t, a0 + i]
    for i in range(Z):
        _tanh_row(poT[i], poT[i], T, one, ex)
        _exp_row(poT[Z + i], poT[Z + i], T, one, ex)
    for t in range(T):
        for i in range(Z):
            mq = poT[i, t]; sq = poT[Z + i, t]
            po[t, i] = mq; po[t, Z + i] = sq
            z[t, i] = mq + sq * eps[t, e0 + i]


@nb.njit(**INLINE)
def _state_updates(fw, buf, win):
    """PVRNN._fused_updates: model.state_update of both layers for steps 0..T-1, each from
    the previous step's states (the true recurrence, written out for the two layers):

        h^l_t = (1 - 1/tau^l) h^l_{t-1} + (1/tau^l) (b^l + W^l [d^l_{t-1} | z^l_t | d^other_{t-1}]),  d^l_t = tanh(h^l_t)
    """
    L1, L2 = fw.layers; B1, B2 = buf.layers
    W1T = L1.WT; b1 = L1.b; tau1 = L1.tau; W2T = L2.WT; b2 = L2.b; tau2 = L2.tau
    h1 = B1.h; d1 = B1.d; z1 = B1.z; h2 = B2.h; d2 = B2.d; z2 = B2.z
    h10, h20 = win.h0; d10, d20 = win.d0
    D1 = b1.shape[0]; D2 = b2.shape[0]; Z1 = z1.shape[1]; Z2 = z2.shape[1]
    D1p = W1T.shape[1]; D2p = W2T.shape[1]
    u1 = np.zeros(D1p, b1.dtype); u2 = np.zeros(D2p, b1.dtype)  # the padding stays 0
    in1 = np.empty(D1 + Z1 + D2, b1.dtype); in2 = np.empty(D2 + Z2 + D1, b1.dtype)
    one = b1.dtype.type(1.0); ex = fw.ex
    c1 = one - one / tau1; c2 = one - one / tau2
    for t in range(win.T):
        if t == 0:
            hp1 = h10; dp1 = d10; hp2 = h20; dp2 = d20
        else:
            hp1 = h1[t - 1]; dp1 = d1[t - 1]; hp2 = h2[t - 1]; dp2 = d2[t - 1]
        # u1 = b1 + [d1_{t-1} | z1_t | d2_{t-1}] @ W1^T,  u2 = b2 + [d2_{t-1} | z2_t | d1_{t-1}] @ W2^T
        for j in range(D1):
            in1[j] = dp1[j]; in2[D2 + Z2 + j] = dp1[j]
        for j in range(D2):
            in1[D1 + Z1 + j] = dp2[j]; in2[j] = dp2[j]
        for j in range(Z1):
            in1[D1 + j] = z1[t, j]
        for j in range(Z2):
            in2[D2 + j] = z2[t, j]
        for i in range(D1):
            u1[i] = b1[i]
        for i in range(D2):
            u2[i] = b2[i]
        _acc_vec_mat(in1, W1T, u1, D1 + Z1 + D2, D1p)
        _acc_vec_mat(in2, W2T, u2, D2 + Z2 + D1, D2p)
        for i in range(D1):
            h1[t, i] = c1 * hp1[i] + u1[i] / tau1
        for i in range(D2):
            h2[t, i] = c2 * hp2[i] + u2[i] / tau2
        _tanh_row(h1[t], d1[t], D1p, one, ex)  # the padding: tanh(0) = 0
        _tanh_row(h2[t], d2[t], D2p, one, ex)


@nb.njit(**INLINE)
def _prior(lw, lb, d_before, T, unit_first, ex):
    """model.prior of one layer for steps 0..T-1, each from the previous step's d (``d_before``
    at step 0):  mu_p = tanh(W d^l_{t-1} + b),  sigma_p = exp(W' d^l_{t-1} + b');  N(0, 1) at
    step 0 when ``unit_first`` (the true t = 0). Fills pr = [mu_p | sigma_p], lsp = log sigma_p,
    and dT (d transposed, which ``_output_reconstruction`` reads too)."""
    PT = lw.PT; p = lw.p; pr = lb.pr; lsp = lb.lsp; d = lb.d; dT = lb.dT; prT = lb.prT
    D = lw.b.shape[0]; Z = lsp.shape[1]; one = p.dtype.type(1.0); zero = p.dtype.type(0.0)
    for i in range(D):
        dT[i, 0] = d_before[i]
    for t in range(T):
        for i in range(D):
            dT[i, t + 1] = d[t, i]
    for i in range(2 * Z):
        for t in range(T):
            prT[i, t] = p[i]
    _acc_mat_T(PT, dT, prT, D, 2 * Z, 0, T)
    for i in range(Z):
        _tanh_row(prT[i], prT[i], T, one, ex)
    for t in range(T):
        for i in range(Z):
            lsp[t, i] = prT[Z + i, t]
            pr[t, i] = prT[i, t]
    for i in range(Z):  # sigma_p = exp(log sigma_p), in place, a row at a time
        _exp_row(prT[Z + i], prT[Z + i], T, one, ex)
    for t in range(T):
        for i in range(Z):
            pr[t, Z + i] = prT[Z + i, t]
    if unit_first:
        for i in range(Z):
            pr[0, i] = zero; pr[0, Z + i] = one; lsp[0, i] = zero


@nb.njit(**INLINE)
def _kl_diag_gaussians(lw, lb, a, T, kl, l):
    """model.kl_diag_gaussians of one layer for steps 0..T-1 (log sigma_q = A_sigma) into kl[:, l]:

        KL = sum_i [ log sigma_p,i - log sigma_q,i + (sigma_q,i^2 + (mu_q,i - mu_p,i)^2) / (2 sigma_p,i^2) - 1/2 ]
    """
    Z = lb.lsp.shape[1]; a0 = lw.a0; po = lb.po; pr = lb.pr; lsp = lb.lsp
    zero = kl.dtype.type(0.0); half = kl.dtype.type(0.5); two = kl.dtype.type(2.0)
    for t in range(T):
        k = zero
        for i in range(Z):
            mq = po[t, i]; sq = po[t, Z + i]; mp = pr[t, i]; sp = pr[t, Z + i]
            dm = mq - mp
            k += lsp[t, i] - a[t, a0 + Z + i] + (sq * sq + dm * dm) / (two * sp * sp) - half
        kl[t, l] = k


@nb.njit(**INLINE)
def _output_reconstruction(fw, dT, x, T, yT, xb, rec, pw, recw):
    """model.output and model.reconstruction_error for steps 0..T-1 (from dT, d^1 transposed):
    X_bar_t = tanh(W_out d^1_t + b_out),  rec_t = ||X_t - X_bar_t||^2, and F's reconstruction
    term recw_t = sum_i pi_i (X_t,i - X_bar_t,i)^2 (inference.weighted_reconstruction_error;
    pi = 1: recw = rec, to the bit)."""
    WoT = fw.WoT; bo = fw.bo
    O = bo.shape[0]; D1 = dT.shape[0]; one = bo.dtype.type(1.0); zero = bo.dtype.type(0.0)
    for i in range(O):
        for t in range(T):
            yT[i, t] = bo[i]
    _acc_mat_T(WoT, dT, yT, D1, O, 1, T)
    for i in range(O):
        _tanh_row(yT[i], yT[i], T, one, fw.ex)
    for t in range(T):
        r = zero; rw = zero
        for i in range(O):
            xv = yT[i, t]; xb[t, i] = xv
            e = x[t, i] - xv
            r += e * e
            rw += (pw[i] * e) * e
        rec[t] = r
        recw[t] = rw


@nb.njit(**INLINE)
def _free_energy(rec, kl, w, T):
    """model.free_energy:  F = sum_t [ ||X_t - X_bar_t||^2 + sum_l w^l KL^l_t ]."""
    F = rec.dtype.type(0.0)
    for t in range(T):
        r = rec[t]
        for l in range(len(w)):
            r += w[l] * kl[t, l]
        F += r
    return F


@nb.njit(**NJ)
def _forward(fw, buf, win):
    """PVRNN.forward and model.free_energy: the posterior pass over the window's T steps;
    fills the buffers and returns F."""
    T = win.T
    for l in range(len(fw.layers)):
        _posterior_sample_z(fw.layers[l], buf.layers[l], win.a, win.eps, T, fw.ex)
    _state_updates(fw, buf, win)
    for l in range(len(fw.layers)):
        _prior(fw.layers[l], buf.layers[l], win.d0[l], T, win.t0, fw.ex)
        _kl_diag_gaussians(fw.layers[l], buf.layers[l], win.a, T, buf.kl, l)
    _output_reconstruction(fw, buf.layers[0].dT, win.x, T, buf.yT, buf.xb, buf.rec, win.pw, buf.recw)
    return _free_energy(buf.recw, buf.kl, win.w, T)


# ---------------------------------------------------------------- backward: the same blocks reversed


@nb.njit(**INLINE)
def _output_reconstruction_backward(xb, x, T, gy, pw):
    """Backward of model.output and the (weighted) reconstruction term to the output's
    pre-activation: dF/dy_t,i = -2 (X_t,i - X_bar_t,i) (1 - X_bar_t,i^2) pi_i."""
    one = xb.dtype.type(1.0); m2 = xb.dtype.type(-2.0)
    for t in range(T):
        for i in range(xb.shape[1]):
            xv = xb[t, i]
            gy[t, i] = m2 * (x[t, i] - xv) * (one - xv * xv) * pw[i]


@nb.njit(**INLINE)
def _kl_backward_prior(lb, w, T):
    """Backward of w * model.kl_diag_gaussians and model.prior to the prior's pre-activations:

        dF/dmu_p = -w (mu_q - mu_p) / sigma_p^2,  dF/dsigma_p = w (1 / sigma_p - (sigma_q^2 + (mu_q - mu_p)^2) / sigma_p^3),
        through tanh (1 - mu_p^2) and exp (sigma_p).
    """
    Z = lb.lsp.shape[1]; po = lb.po; pr = lb.pr; gp = lb.gp; one = gp.dtype.type(1.0)
    for t in range(T):
        for i in range(Z):
            mq = po[t, i]; sq = po[t, Z + i]; mp = pr[t, i]; sp = pr[t, Z + i]
            isp2 = one / (sp * sp); dm = mq - mp
            gp[t, i] = -w * dm * isp2 * (one - mp * mp)
            gp[t, Z + i] = w * (one / sp - (sq * sq + dm * dm) * isp2 / sp) * sp


@nb.njit(**INLINE)
def _state_updates_backward(fw, buf, win):
    """Backward of PVRNN._fused_updates, steps T-1..0: dF/dd_t (from the output, from the
    next step's drives and priors) through tanh and the leak,

        dF/dh_t = dF/dd_t (1 - d_t^2) + (1 - 1/tau) dF/dh_{t+1},  dF/d[d_{t-1} | z_t | d^other_{t-1}] = W^T dF/dh_t / tau,

    plus the prior's pre-activation gradient into d_{t-1} (model.prior); stores dF/dz_t."""
    L1, L2 = fw.layers; B1, B2 = buf.layers
    W1 = L1.Wp; P1 = L1.Pp; tau1 = L1.tau; W2 = L2.Wp; P2 = L2.Pp; tau2 = L2.tau
    d1 = B1.d; gz1 = B1.gz; gp1 = B1.gp; d2 = B2.d; gz2 = B2.gz; gp2 = B2.gp
    Wo = fw.Wop; gy = buf.gy; t0 = win.t0
    D1 = L1.b.shape[0]; D2 = L2.b.shape[0]; Z1 = gz1.shape[1]; Z2 = gz2.shape[1]; O = Wo.shape[0]
    D1p = d1.shape[1]; D2p = d2.shape[1]  # padded: the outputs of the products into d
    f = gy.dtype; one = f.type(1.0); zero = f.type(0.0)
    gd1 = np.zeros(D1p, f); gd2 = np.zeros(D2p, f)  # dF/dd_t from the future (steps > t); padding 0
    gh1 = np.zeros(D1, f); gh2 = np.zeros(D2, f)  # dF/dh_{t+1} carried back through the leak
    nd1 = np.zeros(D1p, f); nd2 = np.zeros(D2p, f)  # dF/dd_{t-1} being accumulated at step t
    gu1 = np.empty(D1, f); gu2 = np.empty(D2, f)
    n1 = W1.shape[1]; n2 = W2.shape[1]  # the drive inputs, padded
    gin1 = np.empty(n1, f); gin2 = np.empty(n2, f)
    c1 = one - one / tau1; c2 = one - one / tau2
    for t in range(win.T - 1, -1, -1):
        _acc_vec_mat(gy[t], Wo, gd1, O, D1p)  # model.output: into d1_t
        for i in range(D1):
            dv = d1[t, i]
            gh1[i] = gd1[i] * (one - dv * dv) + c1 * gh1[i]
            gu1[i] = gh1[i] / tau1
        for i in range(D2):
            dv = d2[t, i]
            gh2[i] = gd2[i] * (one - dv * dv) + c2 * gh2[i]
            gu2[i] = gh2[i] / tau2
        # drive inputs: [d1_{t-1} | z1 | d2_{t-1}] (layer 1); [d2_{t-1} | z2 | d1_{t-1}] (layer 2)
        for j in range(n1):
            gin1[j] = zero
        for j in range(n2):
            gin2[j] = zero
        _acc_vec_mat(gu1, W1, gin1, D1, n1)
        _acc_vec_mat(gu2, W2, gin2, D2, n2)
        for j in range(D1):
            nd1[j] = gin1[j] + gin2[D2 + Z2 + j]
        for j in range(D2):
            nd2[j] = gin1[D1 + Z1 + j] + gin2[j]
        for j in range(Z1):
            gz1[t, j] = gin1[D1 + j]
        for j in range(Z2):
            gz2[t, j] = gin2[D2 + j]
        if not (t == 0 and t0):  # model.prior: into d_{t-1}
            _acc_vec_mat(gp1[t], P1, nd1, 2 * Z1, D1p)
            _acc_vec_mat(gp2[t], P2, nd2, 2 * Z2, D2p)
        for j in range(D1):
            gd1[j] = nd1[j]
        for j in range(D2):
            gd2[j] = nd2[j]


@nb.njit(**INLINE)
def _posterior_sample_z_backward(lw, lb, eps, w, T, g):
    """Backward of model.sample_z, model.posterior and w * model.kl_diag_gaussians to A:

        dF/dmu_q = dF/dz + w (mu_q - mu_p) / sigma_p^2,  dF/dsigma_q = dF/dz eps + w (sigma_q / sigma_p^2 - 1 / sigma_q),
        dF/dA_mu = dF/dmu_q (1 - mu_q^2),  dF/dA_sigma = dF/dsigma_q sigma_q.
    """
    Z = lb.gz.shape[1]; a0 = lw.a0; e0 = lw.e0; po = lb.po; pr = lb.pr; gz = lb.gz
    one = g.dtype.type(1.0)
    for t in range(T):
        for i in range(Z):
            mq = po[t, i]; sq = po[t, Z + i]; mp = pr[t, i]; sp = pr[t, Z + i]
            isp2 = one / (sp * sp); dm = mq - mp
            gmq = gz[t, i] + w * dm * isp2
            gsq = gz[t, i] * eps[t, e0 + i] + w * (sq * isp2 - one / sq)
            g[t, a0 + i] = gmq * (one - mq * mq)
            g[t, a0 + Z + i] = gsq * sq


@nb.njit(**NJ)
def _backward(fw, buf, win):
    """Reverse-mode gradient dF/da into buf.g[:T] (``a``'s layout) from the buffers of ``_forward``."""
    T = win.T
    _output_reconstruction_backward(buf.xb, win.x, T, buf.gy, win.pw)
    for l in range(len(fw.layers)):
        _kl_backward_prior(buf.layers[l], win.w[l], T)
    _state_updates_backward(fw, buf, win)
    for l in range(len(fw.layers)):
        _posterior_sample_z_backward(fw.layers[l], buf.layers[l], win.eps, win.w[l], T, buf.g)


# ---------------------------------------------------------------- the optimiser


@nb.njit(**NJ)
def _adam(a, g, m, v, step, lr, T, beta1=0.9, beta2=0.999, eps=1e-8):
    """One Adam update of a[:T] (PyTorch's formulation)."""
    f = a.dtype.type
    bc1 = f(1.0 - beta1 ** step); bc2 = f(1.0 - beta2 ** step)
    b1 = f(beta1); b2 = f(beta2); c1 = f(1.0 - beta1); c2 = f(1.0 - beta2); lr = f(lr); eps = f(eps)
    for t in range(T):
        for k in range(a.shape[1]):
            gv = g[t, k]
            m[t, k] = b1 * m[t, k] + c1 * gv
            v[t, k] = b2 * v[t, k] + c2 * gv * gv
            a[t, k] -= lr * (m[t, k] / bc1) / (math.sqrt(v[t, k] / bc2) + eps)


@nb.njit(**NJ)
def _optimise(fw, buf, win, iterations, lr):
    """``iterations`` Adam steps on the window's A (moments reset); returns (F before, F after),
    leaves the first pass's reconstruction errors in ``buf.rec0`` (E_r before ER is their
    window mean) and the buffers holding the final posterior pass. Adam is not monotone: if the last
    iterate is worse than the best one seen, the best A is kept (so F after <= F before)."""
    a = win.a; T = win.T; m = buf.m; v = buf.v; best = buf.best
    for t in range(T):
        for k in range(a.shape[1]):
            m[t, k] = 0; v[t, k] = 0
    F0 = 0.0
    Fbest = np.inf
    for it in range(iterations):
        F = _forward(fw, buf, win)
        if it == 0:
            F0 = F
            for t in range(T):
                buf.rec0[t] = buf.rec[t]
        if F < Fbest:
            Fbest = F
            for t in range(T):
                for k in range(a.shape[1]):
                    best[t, k] = a[t, k]
        _backward(fw, buf, win)
        _adam(a, buf.g, m, v, it + 1, lr, T)
    F1 = _forward(fw, buf, win)
    if iterations == 0:
        F0 = F1
        for t in range(T):
            buf.rec0[t] = buf.rec[t]
    elif F1 > Fbest:
        for t in range(T):
            for k in range(a.shape[1]):
                a[t, k] = best[t, k]
        F1 = _forward(fw, buf, win)
    return F0, F1


# ---------------------------------------------------------------- the Python face


STORAGE_PAIRS = 11  # the storage probe (``storage_ratio``): alternated timings per storage,
STORAGE_STEPS = 200  # of this many steps of the recurrence's products each;
STORAGE_MARGIN = 0.97  # float64 storage is taken only where its median time ratio is below this
_STORAGE: dict = {}  # model configuration -> the probe's ratio, once per process


@nb.njit(**NJ)
def _recurrence_products(fw, v, steps):
    """The state recurrence's matrix-vector products alone, in its shapes and order: per step the
    forward's (each layer's inputs times its ``WT``), then as many steps of the backward's (each
    layer's drive gradient times its ``Wp``); every step's inputs are the last step's outputs,
    0.5 + 1e-3 u (bounded, never subnormal), so that each step waits on the last as in the
    recurrence. ``v``: (forward inputs, outputs, ..., backward inputs, outputs, ...) per layer,
    float64. ``storage_ratio``'s probe: its values reach no result."""
    L1, L2 = fw.layers
    f1, u1, f2, u2, b1, o1, b2, o2 = v
    half = u1.dtype.type(0.5); s = u1.dtype.type(1e-3)
    for t in range(steps):
        u1[:] = 0.0
        u2[:] = 0.0
        _acc_vec_mat(f1, L1.WT, u1, L1.WT.shape[0], L1.WT.shape[1])
        _acc_vec_mat(f2, L2.WT, u2, L2.WT.shape[0], L2.WT.shape[1])
        for i in range(min(f1.shape[0], u1.shape[0])):
            f1[i] = half + s * u1[i]
        for i in range(min(f2.shape[0], u2.shape[0])):
            f2[i] = half + s * u2[i]
    for t in range(steps):
        o1[:] = 0.0
        o2[:] = 0.0
        _acc_vec_mat(b1, L1.Wp, o1, L1.Wp.shape[0], L1.Wp.shape[1])
        _acc_vec_mat(b2, L2.Wp, o2, L2.Wp.shape[0], L2.Wp.shape[1])
        for i in range(b1.shape[0]):
            b1[i] = half + s * o1[i]
        for i in range(b2.shape[0]):
            b2[i] = half + s * o2[i]


def storage_ratio(model) -> float:
    """How long the float64 kernels' weight-dependent work takes with float64 storage of a
    float32-valued model's weight matrices, over float32 storage (``Weights.from_model``'s
    ``compact``), on this core. The two storages give the same bits; float32 storage halves the
    bytes the recurrence loads and costs a widening of every element it reads, and which costs
    more depends on the core (docs/fast_path.md, "float32 storage").

    Measured once per process and model configuration, on what the storage changes: the state
    recurrence's products (``_recurrence_products``, the kernels' shapes, inputs drawn from a
    fixed seed, 0: a timing probe, whose values reach no result), ``STORAGE_PAIRS`` alternated
    timings of ``STORAGE_STEPS`` steps per storage; the median of the paired ratios. Only that
    small kernel is compiled twice, not the ER kernels (`bench pvrnn` times the whole iteration
    both ways beside it)."""
    key = repr(model.config)
    if key not in _STORAGE:
        fws = [Weights.from_model(model, np.float64, compact=c) for c in (True, False)]
        rng = np.random.default_rng(0)
        first = fws[0].layers
        sizes = [n for lw in first for n in (lw.WT.shape[0], lw.WT.shape[1])] + \
                [n for lw in first for n in (lw.Wp.shape[0], lw.Wp.shape[1])]
        start = [rng.uniform(0.0, 1.0, n) for n in sizes]
        v = [tuple(_aligned(x) for x in start) for _ in fws]  # each storage its own copies

        def seconds(c):
            t = time.perf_counter()
            _recurrence_products(fws[c], v[c], STORAGE_STEPS)
            return time.perf_counter() - t
        seconds(0); seconds(1)  # compiled or loaded
        _STORAGE[key] = float(np.median([seconds(1) / seconds(0) for _ in range(STORAGE_PAIRS)]))
    return _STORAGE[key]


def compact_is_faster(model) -> bool:
    """Whether ``FastWindow`` stores a float32-valued model's weight matrices in float32 under
    float64 arithmetic: unless float64 storage's ``storage_ratio`` is below ``STORAGE_MARGIN``."""
    return not storage_ratio(model) < STORAGE_MARGIN


class FastWindow:
    """The fast path for one model: loss, gradient and ER optimisation over a window. A
    float32-valued model's weights under float64 arithmetic are stored in whichever type runs
    faster on this core (``compact_is_faster``): the same bits either way."""

    def __init__(self, model, T_max: int = 100, dtype=np.float64, fast_exp: bool = False):
        self.T_max = T_max
        self.fw = self._weights(model, dtype, fast_exp)
        self.buf = Buffers.allocate(self.fw, T_max)

    def _weights(self, model, dtype, fast_exp) -> Weights:
        compact = (dtype == np.float64 and _float32_valued(model)
                   and compact_is_faster(model))
        return Weights.from_model(model, dtype, compact=compact, fast_exp=fast_exp)

    def load_model(self, model) -> None:
        """New weights (of the same configuration) from ``model``, from the next call on."""
        self.fw = self._weights(model, self.fw.dtype, self.fw.fast_exp)

    def window(self, a, eps, x, state0, t0, w, pw=None) -> Window:
        """``pw``: the joint precisions weighting F's reconstruction term (None: the study's F)."""
        return make_window(a, eps, x, state0, t0, w, self.fw.dtype, pw)

    def loss(self, a, eps, x, state0, t0, w, pw=None) -> float:
        return _forward(self.fw, self.buf, self.window(a, eps, x, state0, t0, w, pw))

    def loss_and_grad(self, a, eps, x, state0, t0, w, pw=None):
        win = self.window(a, eps, x, state0, t0, w, pw)
        F = _forward(self.fw, self.buf, win)
        _backward(self.fw, self.buf, win)
        return F, self.buf.g[:win.T].copy()

    def optimise(self, a, eps, x, state0, t0, w, iterations: int, lr: float, pw=None):
        """In place on ``a``; returns (F before, F after); buffers hold the final pass and, in
        ``rec0``, the first pass's reconstruction errors. ``pw``: as ``window``'s."""
        win = self.window(a, eps, x, state0, t0, w, pw)
        F = _optimise(self.fw, self.buf, win, int(iterations), float(lr))
        _hand_back(a, win)
        return F


# ---------------------------------------------------------------- B problems in one call


@nb.njit(**NJ)
def _optimise_batch(fws, bufs, wins, iterations, lrs, F):
    """``_optimise`` of B independent problems (models, windows, w, lr: the b-th of each tuple)
    in one call, problem by problem; F[b] = (F before, F after). Problem b's result is exactly
    ``_optimise`` on it alone (the same kernel)."""
    for b in range(len(wins)):
        F0, F1 = _optimise(fws[b], bufs[b], wins[b], iterations, lrs[b])
        F[b, 0] = F0
        F[b, 1] = F1


def optimise_batch(windows: list, problems: list, iterations: int, lrs) -> np.ndarray:
    """``FastWindow.optimise`` of B problems in one call: ``windows`` B ``FastWindow``s (one
    per problem, of models of one configuration), ``problems`` B tuples (a, eps, x, state0, t0, w[, pw]),
    each ``a`` updated in place; returns (B, 2) [F before, F after]."""
    if len(problems) != len(windows):
        raise ValueError(f"optimise_batch: {len(windows)} windows for {len(problems)} problems")
    if len({(w.fw.storage, type(w.fw.ex)) for w in windows}) > 1:  # e.g. an adapted model among shipped ones, or
        # two exps: one call each (the same results)
        return np.array([w.optimise(*p[:6], iterations, lr, *p[6:]) for w, p, lr in zip(windows, problems, lrs)])
    wins = tuple(fw.window(*p) for fw, p in zip(windows, problems))
    F = np.zeros((len(wins), 2))
    _optimise_batch(tuple(fw.fw for fw in windows), tuple(fw.buf for fw in windows), wins, int(iterations),
                    np.asarray(lrs, dtype=np.float64), F)
    for p, win in zip(problems, wins):
        _hand_back(p[0], win)
    return F


kernel_cache.guard(globals())  # numba caches on this file alone: recompile when a source it imports changed
