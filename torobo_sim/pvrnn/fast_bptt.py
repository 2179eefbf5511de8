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

from torobo_sim.pvrnn.fast import _tanh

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
                d[i] = _tanh(h[i], one)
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
