"""Fast error-regression kernels: numba, hand-written forward and reverse-mode backward over a
window, gradients w.r.t. the window's A only (weights frozen), float64, preallocated buffers.

The maths is exactly ``model.py`` (same equations, same order); ``tests/test_pvrnn_fast.py``
checks loss and gradients against the autograd reference. Layout:

- A window's adaptive variables are one array ``a`` (T, 2*Z1 + 2*Z2), columns
  [A_mu^1 | A_sigma^1 | A_mu^2 | A_sigma^2]; ``eps`` (T, Z1 + Z2) the fixed reparameterisation
  noise [eps^1 | eps^2]; the gradient has ``a``'s layout.
- Matrix-vector products are written as axpy loops over the OUTPUT index (forward, with the
  transposed weights) and over the INPUT index (backward, with the weights as they are), so the
  innermost loop has no floating-point reduction and LLVM vectorises it without fastmath.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numba as nb
import numpy as np

NJ = dict(cache=True, fastmath=False, nogil=True, boundscheck=False)


@nb.njit(cache=True, fastmath=False, inline="always")
def _tanh(x):
    """tanh(x) = 1 - 2 / (1 + exp(2x)): one exp (~3x cheaper than libm tanh), exact to ~1e-16
    absolute, saturates correctly (exp overflow -> 1, underflow -> -1)."""
    return 1.0 - 2.0 / (1.0 + math.exp(2.0 * x))


@nb.njit(cache=True, fastmath=False, inline="always")
def _acc_vec_mat(v, M, out, n_in, n_out):
    """out[:n_out] += v[:n_in] @ M[:n_in, :n_out], four rows of M per pass (fewer loads and
    stores of ``out``; the inner loop over the output index vectorises without fastmath)."""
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


@dataclass
class FastWeights:
    """A model's frozen weights in the fast path's layout (float64, contiguous)."""

    D1: int; D2: int; Z1: int; Z2: int; O: int
    tau1: float; tau2: float
    W1: np.ndarray; W1T: np.ndarray; b1: np.ndarray  # layer 1 drive from [d1 | z1 | d2]
    W2: np.ndarray; W2T: np.ndarray; b2: np.ndarray  # layer 2 drive from [d2 | z2 | d1]
    P1: np.ndarray; P1T: np.ndarray; p1: np.ndarray  # prior 1: rows [mu (Z1) | log sigma (Z1)]
    P2: np.ndarray; P2T: np.ndarray; p2: np.ndarray
    Wo: np.ndarray; WoT: np.ndarray; bo: np.ndarray

    @classmethod
    def from_model(cls, model) -> "FastWeights":
        def n(t):
            return np.ascontiguousarray(t.detach().cpu().double().numpy())
        c = model.config
        (D1, D2), (Z1, Z2) = c.d_sizes, c.z_sizes
        W1 = np.concatenate([n(model.w_dd[0].weight), n(model.w_zd[0].weight), n(model.w_top_down.weight)], 1)
        W2 = np.concatenate([n(model.w_dd[1].weight), n(model.w_zd[1].weight), n(model.w_bottom_up.weight)], 1)
        P1 = np.concatenate([n(model.prior_mu[0].weight), n(model.prior_sigma[0].weight)], 0)
        P2 = np.concatenate([n(model.prior_mu[1].weight), n(model.prior_sigma[1].weight)], 0)
        p1 = np.concatenate([n(model.prior_mu[0].bias), n(model.prior_sigma[0].bias)])
        p2 = np.concatenate([n(model.prior_mu[1].bias), n(model.prior_sigma[1].bias)])
        Wo = n(model.w_out.weight)
        T = np.ascontiguousarray
        return cls(D1, D2, Z1, Z2, c.out_dim, float(c.taus[0]), float(c.taus[1]),
                   W1, T(W1.T), n(model.w_dd[0].bias), W2, T(W2.T), n(model.w_dd[1].bias),
                   P1, T(P1.T), p1, P2, T(P2.T), p2, Wo, T(Wo.T), n(model.w_out.bias))

    def args(self):
        return (self.W1, self.W1T, self.b1, self.W2, self.W2T, self.b2, self.P1, self.P1T, self.p1,
                self.P2, self.P2T, self.p2, self.Wo, self.WoT, self.bo, self.tau1, self.tau2)


class Buffers:
    """Preallocated per-window buffers (sized for ``T_max`` steps)."""

    def __init__(self, fw: FastWeights, T_max: int):
        D1, D2, Z1, Z2, O = fw.D1, fw.D2, fw.Z1, fw.Z2, fw.O
        f = lambda *s: np.zeros(s)  # noqa: E731
        self.h1, self.d1, self.h2, self.d2 = f(T_max, D1), f(T_max, D1), f(T_max, D2), f(T_max, D2)
        self.pr1, self.pr2 = f(T_max, 2 * Z1), f(T_max, 2 * Z2)  # [mu_p | sigma_p]
        self.po1, self.po2 = f(T_max, 2 * Z1), f(T_max, 2 * Z2)  # [mu_q | sigma_q]
        self.xb = f(T_max, O)
        self.rec, self.kl = f(T_max), f(T_max, 2)
        self.lsp1, self.lsp2 = f(T_max, Z1), f(T_max, Z2)  # log sigma_p (pre-activation)
        self.work = f(4 * (D1 + D2 + Z1 + Z2 + O) + 16)

    def args(self):
        return (self.h1, self.d1, self.h2, self.d2, self.pr1, self.pr2, self.po1, self.po2,
                self.xb, self.rec, self.kl, self.lsp1, self.lsp2)


@nb.njit(**NJ)
def _forward(W1, W1T, b1, W2, W2T, b2, P1, P1T, p1, P2, P2T, p2, Wo, WoT, bo, tau1, tau2,
             a, eps, x, T, h10, d10, h20, d20, t0, w1, w2,
             h1, d1, h2, d2, pr1, pr2, po1, po2, xb, rec, kl, lsp1, lsp2):
    """Posterior pass over the window's T steps; fills the buffers and returns F."""
    D1 = b1.shape[0]; D2 = b2.shape[0]; Z1 = p1.shape[0] // 2; Z2 = p2.shape[0] // 2; O = bo.shape[0]
    z1 = np.empty(Z1); z2 = np.empty(Z2); u1 = np.empty(D1); u2 = np.empty(D2); y = np.empty(O)
    in1 = np.empty(D1 + Z1 + D2); in2 = np.empty(D2 + Z2 + D1)
    F = 0.0
    for t in range(T):
        if t == 0:
            hp1 = h10; dp1 = d10; hp2 = h20; dp2 = d20
        else:
            hp1 = h1[t - 1]; dp1 = d1[t - 1]; hp2 = h2[t - 1]; dp2 = d2[t - 1]
        # priors from the previous d (unit Gaussian at the true t = 0)
        if t == 0 and t0:
            for i in range(Z1):
                pr1[t, i] = 0.0; pr1[t, Z1 + i] = 1.0; lsp1[t, i] = 0.0
            for i in range(Z2):
                pr2[t, i] = 0.0; pr2[t, Z2 + i] = 1.0; lsp2[t, i] = 0.0
        else:
            for i in range(2 * Z1):
                pr1[t, i] = p1[i]
            _acc_vec_mat(dp1, P1T, pr1[t], D1, 2 * Z1)
            for i in range(2 * Z2):
                pr2[t, i] = p2[i]
            _acc_vec_mat(dp2, P2T, pr2[t], D2, 2 * Z2)
            for i in range(Z1):
                lsp1[t, i] = pr1[t, Z1 + i]
                pr1[t, i] = _tanh(pr1[t, i]); pr1[t, Z1 + i] = math.exp(pr1[t, Z1 + i])
            for i in range(Z2):
                lsp2[t, i] = pr2[t, Z2 + i]
                pr2[t, i] = _tanh(pr2[t, i]); pr2[t, Z2 + i] = math.exp(pr2[t, Z2 + i])
        # posteriors, z, KL
        k1 = 0.0
        for i in range(Z1):
            mq = _tanh(a[t, i]); sq = math.exp(a[t, Z1 + i])
            po1[t, i] = mq; po1[t, Z1 + i] = sq
            z1[i] = mq + sq * eps[t, i]
            mp = pr1[t, i]; sp = pr1[t, Z1 + i]
            k1 += lsp1[t, i] - a[t, Z1 + i] + (sq * sq + (mq - mp) ** 2) / (2.0 * sp * sp) - 0.5
        k2 = 0.0
        o2 = 2 * Z1
        for i in range(Z2):
            mq = _tanh(a[t, o2 + i]); sq = math.exp(a[t, o2 + Z2 + i])
            po2[t, i] = mq; po2[t, Z2 + i] = sq
            z2[i] = mq + sq * eps[t, Z1 + i]
            mp = pr2[t, i]; sp = pr2[t, Z2 + i]
            k2 += lsp2[t, i] - a[t, o2 + Z2 + i] + (sq * sq + (mq - mp) ** 2) / (2.0 * sp * sp) - 0.5
        kl[t, 0] = k1; kl[t, 1] = k2
        # leaky-integrator updates from the previous states (both layers in parallel):
        # u1 = b1 + [d1_{t-1} | z1 | d2_{t-1}] @ W1^T,  u2 = b2 + [d2_{t-1} | z2 | d1_{t-1}] @ W2^T
        for j in range(D1):
            in1[j] = dp1[j]; in2[D2 + Z2 + j] = dp1[j]
        for j in range(D2):
            in1[D1 + Z1 + j] = dp2[j]; in2[j] = dp2[j]
        for j in range(Z1):
            in1[D1 + j] = z1[j]
        for j in range(Z2):
            in2[D2 + j] = z2[j]
        for i in range(D1):
            u1[i] = b1[i]
        for i in range(D2):
            u2[i] = b2[i]
        _acc_vec_mat(in1, W1T, u1, D1 + Z1 + D2, D1)
        _acc_vec_mat(in2, W2T, u2, D2 + Z2 + D1, D2)
        c1 = 1.0 - 1.0 / tau1; c2 = 1.0 - 1.0 / tau2
        for i in range(D1):
            hv = c1 * hp1[i] + u1[i] / tau1
            h1[t, i] = hv; d1[t, i] = _tanh(hv)
        for i in range(D2):
            hv = c2 * hp2[i] + u2[i] / tau2
            h2[t, i] = hv; d2[t, i] = _tanh(hv)
        # output and reconstruction error
        for i in range(O):
            y[i] = bo[i]
        _acc_vec_mat(d1[t], WoT, y, D1, O)
        r = 0.0
        for i in range(O):
            xv = _tanh(y[i]); xb[t, i] = xv
            r += (x[t, i] - xv) ** 2
        rec[t] = r
        F += r + w1 * k1 + w2 * k2
    return F


@nb.njit(**NJ)
def _backward(W1, W1T, b1, W2, W2T, b2, P1, P1T, p1, P2, P2T, p2, Wo, WoT, bo, tau1, tau2,
              a, eps, x, T, h10, d10, h20, d20, t0, w1, w2,
              h1, d1, h2, d2, pr1, pr2, po1, po2, xb, rec, kl, lsp1, lsp2, g):
    """Reverse-mode gradient dF/da (T, 2*Z1 + 2*Z2) from the buffers of ``_forward``."""
    D1 = b1.shape[0]; D2 = b2.shape[0]; Z1 = p1.shape[0] // 2; Z2 = p2.shape[0] // 2; O = bo.shape[0]
    gd1 = np.zeros(D1); gd2 = np.zeros(D2)  # dF/dd_t from the future (steps > t)
    gh1 = np.zeros(D1); gh2 = np.zeros(D2)  # dF/dh_{t+1} carried back through the leak
    nd1 = np.zeros(D1); nd2 = np.zeros(D2)  # dF/dd_{t-1} being accumulated at step t
    gu1 = np.empty(D1); gu2 = np.empty(D2); gy = np.empty(O)
    gz1 = np.empty(Z1); gz2 = np.empty(Z2); gp1 = np.empty(2 * Z1); gp2 = np.empty(2 * Z2)
    gin1 = np.empty(D1 + Z1 + D2); gin2 = np.empty(D2 + Z2 + D1)
    c1 = 1.0 - 1.0 / tau1; c2 = 1.0 - 1.0 / tau2
    for t in range(T - 1, -1, -1):
        # output: dF/dy = -2 (x - xb) (1 - xb^2); into d1_t
        for i in range(O):
            xv = xb[t, i]
            gy[i] = -2.0 * (x[t, i] - xv) * (1.0 - xv * xv)
        _acc_vec_mat(gy, Wo, gd1, O, D1)
        # through tanh and the leak: dF/dh_t, then the drive u_t = tau * ... / tau
        for i in range(D1):
            dv = d1[t, i]
            gh1[i] = gd1[i] * (1.0 - dv * dv) + c1 * gh1[i]
            gu1[i] = gh1[i] / tau1
        for i in range(D2):
            dv = d2[t, i]
            gh2[i] = gd2[i] * (1.0 - dv * dv) + c2 * gh2[i]
            gu2[i] = gh2[i] / tau2
        # drive inputs: [d1_{t-1} | z1 | d2_{t-1}] (layer 1); [d2_{t-1} | z2 | d1_{t-1}] (layer 2)
        for j in range(D1 + Z1 + D2):
            gin1[j] = 0.0
        for j in range(D2 + Z2 + D1):
            gin2[j] = 0.0
        _acc_vec_mat(gu1, W1, gin1, D1, D1 + Z1 + D2)
        _acc_vec_mat(gu2, W2, gin2, D2, D2 + Z2 + D1)
        for j in range(D1):
            nd1[j] = gin1[j] + gin2[D2 + Z2 + j]
        for j in range(D2):
            nd2[j] = gin1[D1 + Z1 + j] + gin2[j]
        for j in range(Z1):
            gz1[j] = gin1[D1 + j]
        for j in range(Z2):
            gz2[j] = gin2[D2 + j]
        # z = mu_q + sigma_q eps; KL(q || p) weighted by w; into A and into the prior
        o2 = 2 * Z1
        for i in range(Z1):
            mq = po1[t, i]; sq = po1[t, Z1 + i]; mp = pr1[t, i]; sp = pr1[t, Z1 + i]
            isp2 = 1.0 / (sp * sp); dm = mq - mp
            gmq = gz1[i] + w1 * dm * isp2
            gsq = gz1[i] * eps[t, i] + w1 * (sq * isp2 - 1.0 / sq)
            g[t, i] = gmq * (1.0 - mq * mq)
            g[t, Z1 + i] = gsq * sq
            gp1[i] = -w1 * dm * isp2 * (1.0 - mp * mp)  # through tanh of the prior mean
            gp1[Z1 + i] = w1 * (1.0 / sp - (sq * sq + dm * dm) * isp2 / sp) * sp  # through exp
        for i in range(Z2):
            mq = po2[t, i]; sq = po2[t, Z2 + i]; mp = pr2[t, i]; sp = pr2[t, Z2 + i]
            isp2 = 1.0 / (sp * sp); dm = mq - mp
            gmq = gz2[i] + w2 * dm * isp2
            gsq = gz2[i] * eps[t, Z1 + i] + w2 * (sq * isp2 - 1.0 / sq)
            g[t, o2 + i] = gmq * (1.0 - mq * mq)
            g[t, o2 + Z2 + i] = gsq * sq
            gp2[i] = -w2 * dm * isp2 * (1.0 - mp * mp)
            gp2[Z2 + i] = w2 * (1.0 / sp - (sq * sq + dm * dm) * isp2 / sp) * sp
        if not (t == 0 and t0):
            _acc_vec_mat(gp1, P1, nd1, 2 * Z1, D1)
            _acc_vec_mat(gp2, P2, nd2, 2 * Z2, D2)
        for j in range(D1):
            gd1[j] = nd1[j]
        for j in range(D2):
            gd2[j] = nd2[j]


@nb.njit(**NJ)
def _adam(a, g, m, v, step, lr, T, beta1=0.9, beta2=0.999, eps=1e-8):
    """One Adam update of a[:T] (PyTorch's formulation)."""
    bc1 = 1.0 - beta1 ** step; bc2 = 1.0 - beta2 ** step
    for t in range(T):
        for k in range(a.shape[1]):
            gv = g[t, k]
            m[t, k] = beta1 * m[t, k] + (1.0 - beta1) * gv
            v[t, k] = beta2 * v[t, k] + (1.0 - beta2) * gv * gv
            a[t, k] -= lr * (m[t, k] / bc1) / (math.sqrt(v[t, k] / bc2) + eps)


@nb.njit(**NJ)
def _optimise(W1, W1T, b1, W2, W2T, b2, P1, P1T, p1, P2, P2T, p2, Wo, WoT, bo, tau1, tau2,
              a, eps, x, T, h10, d10, h20, d20, t0, w1, w2,
              h1, d1, h2, d2, pr1, pr2, po1, po2, xb, rec, kl, lsp1, lsp2, g, m, v, best, iterations, lr):
    """``iterations`` Adam steps on the window's A (moments reset); returns (F before, F after)
    and leaves the buffers holding the final posterior pass. Adam is not monotone: if the last
    iterate is worse than the best one seen, the best A is kept (so F after <= F before)."""
    for t in range(T):
        for k in range(a.shape[1]):
            m[t, k] = 0.0; v[t, k] = 0.0
    F0 = 0.0
    Fbest = np.inf
    for it in range(iterations):
        F = _forward(W1, W1T, b1, W2, W2T, b2, P1, P1T, p1, P2, P2T, p2, Wo, WoT, bo, tau1, tau2,
                     a, eps, x, T, h10, d10, h20, d20, t0, w1, w2, h1, d1, h2, d2, pr1, pr2, po1, po2, xb, rec, kl, lsp1, lsp2)
        if it == 0:
            F0 = F
        if F < Fbest:
            Fbest = F
            for t in range(T):
                for k in range(a.shape[1]):
                    best[t, k] = a[t, k]
        _backward(W1, W1T, b1, W2, W2T, b2, P1, P1T, p1, P2, P2T, p2, Wo, WoT, bo, tau1, tau2,
                  a, eps, x, T, h10, d10, h20, d20, t0, w1, w2, h1, d1, h2, d2, pr1, pr2, po1, po2, xb, rec, kl, lsp1, lsp2, g)
        _adam(a, g, m, v, it + 1, lr, T)
    F1 = _forward(W1, W1T, b1, W2, W2T, b2, P1, P1T, p1, P2, P2T, p2, Wo, WoT, bo, tau1, tau2,
                  a, eps, x, T, h10, d10, h20, d20, t0, w1, w2, h1, d1, h2, d2, pr1, pr2, po1, po2, xb, rec, kl, lsp1, lsp2)
    if iterations == 0:
        F0 = F1
    elif F1 > Fbest:
        for t in range(T):
            for k in range(a.shape[1]):
                a[t, k] = best[t, k]
        F1 = _forward(W1, W1T, b1, W2, W2T, b2, P1, P1T, p1, P2, P2T, p2, Wo, WoT, bo, tau1, tau2,
                      a, eps, x, T, h10, d10, h20, d20, t0, w1, w2, h1, d1, h2, d2, pr1, pr2, po1, po2, xb, rec, kl, lsp1, lsp2)
    return F0, F1


class FastWindow:
    """The fast path for one model: loss, gradient and ER optimisation over a window."""

    def __init__(self, model, T_max: int = 100):
        self.fw = FastWeights.from_model(model)
        self.buf = Buffers(self.fw, T_max)
        self.T_max = T_max
        n_a = 2 * (self.fw.Z1 + self.fw.Z2)
        self.g = np.zeros((T_max, n_a)); self.m = np.zeros((T_max, n_a)); self.v = np.zeros((T_max, n_a))
        self.best = np.zeros((T_max, n_a))

    def _common(self, a, eps, x, state0, t0, w):
        T = len(x)
        h10, d10, h20, d20 = (np.ascontiguousarray(s, dtype=np.float64) for s in state0)
        return (a, eps, x, T, h10, d10, h20, d20, bool(t0), float(w[0]), float(w[1]))

    def loss(self, a, eps, x, state0, t0, w) -> float:
        return _forward(*self.fw.args(), *self._common(a, eps, x, state0, t0, w), *self.buf.args())

    def loss_and_grad(self, a, eps, x, state0, t0, w):
        c = self._common(a, eps, x, state0, t0, w)
        F = _forward(*self.fw.args(), *c, *self.buf.args())
        g = np.zeros_like(a)
        _backward(*self.fw.args(), *c, *self.buf.args(), g)
        return F, g

    def optimise(self, a, eps, x, state0, t0, w, iterations: int, lr: float):
        """In place on ``a``; returns (F before, F after); buffers hold the final pass."""
        c = self._common(a, eps, x, state0, t0, w)
        return _optimise(*self.fw.args(), *c, *self.buf.args(), self.g, self.m, self.v, self.best, int(iterations), float(lr))
