"""The fused state recurrence of ``PVRNN._fused_updates`` as a torch autograd Function with
numba forward and backward loops, for full-BPTT training (``Trainer(..., chunk_len=None)``,
docs/pvrnn.md): over thousands of steps the recurrence's per-step torch calls, not its
arithmetic, are what an epoch costs.

Forward, for t = 0..T-1 and each sequence b of the batch (``fused_recurrence``):

    h_t = zin_t + d_{t-1} Wt + leak * h_{t-1},   d_t = tanh(h_t)      (h_{-1}, d_{-1}: the state before)

Backward (reverse mode), for t = T-1..0, with g_d the gradient reaching d_t from the outputs
and from step t + 1:

    g_h_t = g_d_t (1 - d_t^2) + leak * g_h_{t+1},   g_zin_t = g_h_t,   g_Wt += d_{t-1}^T g_h_t,
    g_d_{t-1} += g_h_t Wt^T;   and for the state before: g_h_{-1} = leak * g_h_0, g_d_{-1} = g_h_0 Wt^T.

The same equation as ``_fused_updates``' torch loop; the sums run in another order than
torch's matrix products, so float32 results differ from it in the last bits
(``tests/test_train.py`` checks values and gradients against it).
"""

from __future__ import annotations

import numba as nb
import numpy as np
import torch

from torobo_sim import kernel_cache
from torobo_sim.pvrnn.fast import LIBM, _tanh

NJ = dict(cache=True, fastmath=False, nogil=True, boundscheck=False, error_model="numpy")


@nb.njit(**NJ)
def _recurrence_forward(zin, Wt, leak, h0, d0, H, Dall):
    """H[b, t], Dall[b, t] = h_t, d_t of the recurrence above, for every sequence b."""
    B, T, D = zin.shape
    one = Wt.dtype.type(1.0)
    u = np.empty(D, Wt.dtype)
    for b in range(B):
        hp = h0[b]; dp = d0[b]
        for t in range(T):
            for i in range(D):
                u[i] = zin[b, t, i]
            for j in range(D):  # u += d_{t-1} Wt, row by row (the output index innermost: vectorises)
                v = dp[j]
                for i in range(D):
                    u[i] += v * Wt[j, i]
            h = H[b, t]; d = Dall[b, t]
            for i in range(D):
                h[i] = u[i] + leak[i] * hp[i]
            for i in range(D):
                d[i] = _tanh(h[i], one, LIBM)
            hp = h; dp = d


@nb.njit(**NJ)
def _recurrence_backward(gD, gH_last, WtT, leak, d0, Dall, gzin, gWt, gh0, gd0):
    """The reverse pass above (``WtT`` = Wt transposed): gzin (B, T, D), gWt (D, D), gh0, gd0 (B, D)."""
    B, T, D = gD.shape
    one = WtT.dtype.type(1.0)
    gh = np.empty(D, WtT.dtype)
    gd = np.empty(D, WtT.dtype)
    for i in range(D):
        for j in range(D):
            gWt[i, j] = 0
    for b in range(B):
        for i in range(D):
            gh[i] = gH_last[b, i]  # g_h of the final state, carried back through the leak below
            gd[i] = 0
        for t in range(T - 1, -1, -1):
            d = Dall[b, t]
            for i in range(D):
                gh[i] = (gD[b, t, i] + gd[i]) * (one - d[i] * d[i]) + (leak[i] * gh[i] if t < T - 1 else gh[i])
            g = gzin[b, t]
            for i in range(D):
                g[i] = gh[i]
            dp = Dall[b, t - 1] if t > 0 else d0[b]
            for j in range(D):  # gWt += d_{t-1}^T g_h
                v = dp[j]
                for i in range(D):
                    gWt[j, i] += v * gh[i]
            for j in range(D):  # g_d_{t-1} = g_h Wt^T, row by row of Wt^T (vectorises)
                gd[j] = 0
            for i in range(D):
                v = gh[i]
                for j in range(D):
                    gd[j] += v * WtT[i, j]
        for i in range(D):
            gh0[b, i] = leak[i] * gh[i]
            gd0[b, i] = gd[i]


class _FusedRecurrence(torch.autograd.Function):
    @staticmethod
    def forward(ctx, zin, Wt, leak, h0, d0):
        c = lambda x: np.ascontiguousarray(x.detach().numpy())  # noqa: E731
        z, W, lk, h, d = c(zin), c(Wt), c(leak), c(h0), c(d0)
        H = np.empty_like(z); Dall = np.empty_like(z)
        _recurrence_forward(z, W, lk, h, d, H, Dall)
        Dt = torch.from_numpy(Dall)
        ctx.save_for_backward(Wt.detach(), leak.detach(), d0.detach(), Dt)
        return Dt, torch.from_numpy(H[:, -1].copy())

    @staticmethod
    def backward(ctx, gD, gH_last):
        Wt, leak, d0, Dall = ctx.saved_tensors
        c = lambda x: np.ascontiguousarray(x.numpy())  # noqa: E731
        gDn = c(gD) if gD is not None else np.zeros(Dall.shape, Dall.numpy().dtype)
        gHn = c(gH_last) if gH_last is not None else np.zeros(d0.shape, gDn.dtype)
        gzin = np.empty_like(gDn); gWt = np.empty(Wt.shape, gDn.dtype)
        gh0 = np.empty(d0.shape, gDn.dtype); gd0 = np.empty(d0.shape, gDn.dtype)
        _recurrence_backward(gDn, gHn, c(Wt.t()), c(leak), c(d0), c(Dall), gzin, gWt, gh0, gd0)
        return torch.from_numpy(gzin), torch.from_numpy(gWt), None, torch.from_numpy(gh0), torch.from_numpy(gd0)


def fused_recurrence(zin: torch.Tensor, Wt: torch.Tensor, leak: torch.Tensor, h0: torch.Tensor, d0: torch.Tensor):
    """The recurrence above for zin (B, T, D), Wt (D, D), leak (D,), h0, d0 (B, D) -> (d of every
    step (B, T, D), h of the last step (B, D)); differentiable in zin, Wt, h0 and d0."""
    return _FusedRecurrence.apply(zin.contiguous(), Wt.contiguous(), leak.contiguous(), h0.contiguous(), d0.contiguous())


# ---------------------------------------------------------------- the window's weight gradient (online adaptation)
#
# dF/dtheta of one error-regression window (``fast.py``'s buffers and layout) for every weight of
# the model, A held fixed (online adaptation, ``pvrnn/adapt.py``): the reverse pass of
# ``fast._backward`` with each weight's gradient summed over the window's steps as it goes:
#
#     dF/dW_out += g_y,t d^1_t^T,   dF/db_out += g_y,t                                   (model.output)
#     dF/dP^l  += g_p,t d^l_{t-1}^T, dF/dp^l += g_p,t      (model.prior; none at the true t = 0)
#     dF/dW^l  += g_u,t [d^l_{t-1} | z^l_t | d^other_{t-1}]^T,  dF/db^l += g_u,t,   g_u,t = dF/dh^l_t / tau^l
#                                                                                     (model.state_update)
#
# with g_y, g_p (the output's and the prior's pre-activation gradients) and dF/dh (through tanh
# and the leak) exactly as ``fast._backward`` computes them. The state before the window is held
# fixed (the window's truncation, as for A).

from torobo_sim.pvrnn.fast import _acc_vec_mat, _forward, _kl_backward_prior  # noqa: E402


@nb.njit(**NJ)
def _output_backward(xb, x, T, gy):
    """Backward of model.output and model.reconstruction_error to the output's pre-activation
    (as ``fast._backward``'s first block): dF/dy_t = -2 (X_t - X_bar_t) (1 - X_bar_t^2)."""
    one = xb.dtype.type(1.0); m2 = xb.dtype.type(-2.0)
    for t in range(T):
        for i in range(xb.shape[1]):
            xv = xb[t, i]
            gy[t, i] = m2 * (x[t, i] - xv) * (one - xv * xv)


@nb.njit(**NJ)
def _outer_acc(G, u, v, n_out, n_in):
    """G[:n_out, :n_in] += u[:n_out] v[:n_in]^T (the inner loop over the input index vectorises)."""
    for i in range(n_out):
        ui = u[i]
        for j in range(n_in):
            G[i, j] += ui * v[j]


@nb.njit(**NJ)
def _weight_backward(fw, buf, win, gW1, gb1, gP1, gpb1, gW2, gb2, gP2, gpb2, gWo, gbo):
    """The weight gradients above into the (zeroed) arrays, from the buffers of ``fast._forward``."""
    T = win.T
    _output_backward(buf.xb, win.x, T, buf.gy)
    for l in range(len(fw.layers)):
        _kl_backward_prior(buf.layers[l], win.w[l], T)
    L1, L2 = fw.layers; B1, B2 = buf.layers
    W1 = L1.Wp; P1 = L1.Pp; tau1 = L1.tau; W2 = L2.Wp; P2 = L2.Pp; tau2 = L2.tau
    d1 = B1.d; z1 = B1.z; gp1 = B1.gp; d2 = B2.d; z2 = B2.z; gp2 = B2.gp
    Wo = fw.Wop; gy = buf.gy; t0 = win.t0
    d10, d20 = win.d0
    D1 = L1.b.shape[0]; D2 = L2.b.shape[0]; Z1 = z1.shape[1]; Z2 = z2.shape[1]; O = Wo.shape[0]
    D1p = d1.shape[1]; D2p = d2.shape[1]
    f = gy.dtype; one = f.type(1.0); zero = f.type(0.0)
    gd1 = np.zeros(D1p, f); gd2 = np.zeros(D2p, f)
    gh1 = np.zeros(D1, f); gh2 = np.zeros(D2, f)
    nd1 = np.zeros(D1p, f); nd2 = np.zeros(D2p, f)
    gu1 = np.empty(D1, f); gu2 = np.empty(D2, f)
    n1 = W1.shape[1]; n2 = W2.shape[1]
    gin1 = np.empty(n1, f); gin2 = np.empty(n2, f)
    in1 = np.empty(D1 + Z1 + D2, f); in2 = np.empty(D2 + Z2 + D1, f)
    c1 = one - one / tau1; c2 = one - one / tau2
    for t in range(T - 1, -1, -1):
        dp1 = d10 if t == 0 else d1[t - 1]
        dp2 = d20 if t == 0 else d2[t - 1]
        _outer_acc(gWo, gy[t], d1[t], O, D1)  # model.output
        for i in range(O):
            gbo[i] += gy[t, i]
        if not (t == 0 and t0):  # model.prior, from d_{t-1}
            _outer_acc(gP1, gp1[t], dp1, 2 * Z1, D1)
            _outer_acc(gP2, gp2[t], dp2, 2 * Z2, D2)
            for i in range(2 * Z1):
                gpb1[i] += gp1[t, i]
            for i in range(2 * Z2):
                gpb2[i] += gp2[t, i]
        _acc_vec_mat(gy[t], Wo, gd1, O, D1p)
        for i in range(D1):
            dv = d1[t, i]
            gh1[i] = gd1[i] * (one - dv * dv) + c1 * gh1[i]
            gu1[i] = gh1[i] / tau1
        for i in range(D2):
            dv = d2[t, i]
            gh2[i] = gd2[i] * (one - dv * dv) + c2 * gh2[i]
            gu2[i] = gh2[i] / tau2
        # model.state_update: the drive's inputs [d1_{t-1} | z1_t | d2_{t-1}], [d2_{t-1} | z2_t | d1_{t-1}]
        for j in range(D1):
            in1[j] = dp1[j]; in2[D2 + Z2 + j] = dp1[j]
        for j in range(D2):
            in1[D1 + Z1 + j] = dp2[j]; in2[j] = dp2[j]
        for j in range(Z1):
            in1[D1 + j] = z1[t, j]
        for j in range(Z2):
            in2[D2 + j] = z2[t, j]
        _outer_acc(gW1, gu1, in1, D1, D1 + Z1 + D2)
        _outer_acc(gW2, gu2, in2, D2, D2 + Z2 + D1)
        for i in range(D1):
            gb1[i] += gu1[i]
        for i in range(D2):
            gb2[i] += gu2[i]
        # on to step t - 1, as fast._state_updates_backward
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
        if not (t == 0 and t0):
            _acc_vec_mat(gp1[t], P1, nd1, 2 * Z1, D1p)
            _acc_vec_mat(gp2[t], P2, nd2, 2 * Z2, D2p)
        for j in range(D1):
            gd1[j] = nd1[j]
        for j in range(D2):
            gd2[j] = nd2[j]


def window_weight_gradient(window, a, eps, x, state0, t0, w) -> tuple[float, dict]:
    """(F, dF/dtheta) of one window on the fast path (``window`` a ``fast.FastWindow``; the
    problem as ``FastWindow.loss_and_grad`` takes it): one forward pass, then the reverse pass
    above. dF/dtheta is a dict in the model's ``state_dict`` names and shapes, float64."""
    fw, buf = window.fw, window.buf
    win = window.window(a, eps, x, state0, t0, w)
    F = _forward(fw, buf, win)
    f = fw.dtype
    L1, L2 = fw.layers
    g = [np.zeros(s, f) for s in (L1.W.shape, L1.b.shape, L1.P.shape, L1.p.shape, L2.W.shape, L2.b.shape,
                                  L2.P.shape, L2.p.shape, fw.Wo.shape, fw.bo.shape)]
    _weight_backward(fw, buf, win, *g)
    gW1, gb1, gP1, gpb1, gW2, gb2, gP2, gpb2, gWo, gbo = (np.asarray(v, dtype=np.float64) for v in g)
    D1, D2 = L1.b.shape[0], L2.b.shape[0]
    Z1, Z2 = L1.p.shape[0] // 2, L2.p.shape[0] // 2
    out = {
        "w_dd.0.weight": gW1[:, :D1], "w_dd.0.bias": gb1, "w_dd.1.weight": gW2[:, :D2], "w_dd.1.bias": gb2,
        "w_zd.0.weight": gW1[:, D1:D1 + Z1], "w_zd.1.weight": gW2[:, D2:D2 + Z2],
        "w_top_down.weight": gW1[:, D1 + Z1:], "w_bottom_up.weight": gW2[:, D2 + Z2:],
        "prior_mu.0.weight": gP1[:Z1], "prior_mu.0.bias": gpb1[:Z1], "prior_mu.1.weight": gP2[:Z2],
        "prior_mu.1.bias": gpb2[:Z2], "prior_sigma.0.weight": gP1[Z1:], "prior_sigma.0.bias": gpb1[Z1:],
        "prior_sigma.1.weight": gP2[Z2:], "prior_sigma.1.bias": gpb2[Z2:], "w_out.weight": gWo, "w_out.bias": gbo,
    }
    return float(F), {k: np.ascontiguousarray(v) for k, v in out.items()}


kernel_cache.guard(globals())  # numba caches on this file alone: recompile when a source it imports changed
