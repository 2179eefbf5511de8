"""Where an ER iteration's time goes: the fast path's blocks (``pvrnn/fast.py``) timed inside one
compiled loop with the CPU's time-stamp counter, so that no Python call or timer sits between
them (``bench pvrnn``'s ``profile``).

``_profiled_iterations`` runs ``iterations`` ER iterations exactly as ``fast._optimise`` does
(forward, backward, Adam, block by block in ``_forward``'s and ``_backward``'s order) and adds
each block's counter ticks into one slot of ``BLOCKS``; the shares of the total are the
profile. The counter runs at a constant rate (``constant_tsc``), so shares are shares of time.
"""

from __future__ import annotations

import numba as nb
import numpy as np
from llvmlite import ir as llvm_ir
from numba import types
from numba.extending import intrinsic

from torobo_sim import kernel_cache
from torobo_sim.pvrnn import fast as K

# the blocks, in the order an iteration runs them; "time-parallel" blocks loop over the window's
# steps independently, the recurrence is sequential in t
BLOCKS = ("posterior and z", "recurrence (forward)", "prior", "KL", "output and reconstruction",
          "output (backward)", "KL and prior (backward)", "recurrence (backward)", "posterior (backward)", "Adam")


@intrinsic
def _ticks(typingctx):
    """The CPU's cycle/time-stamp counter (LLVM's ``readcyclecounter``)."""
    def codegen(context, builder, sig, args):
        fn = builder.module.declare_intrinsic("llvm.readcyclecounter", fnty=llvm_ir.FunctionType(llvm_ir.IntType(64), []))
        return builder.call(fn, [])
    return types.uint64(), codegen


@nb.njit(cache=True, nogil=True, fastmath=False, error_model="numpy")
def _profiled_iterations(fw, buf, win, iterations, lr, ticks):
    a = win.a; T = win.T; m = buf.m; v = buf.v
    L = len(fw.layers)
    for it in range(iterations):
        c0 = _ticks()
        for l in range(L):
            K._posterior_sample_z(fw.layers[l], buf.layers[l], win.a, win.eps, T, fw.ex)
        c1 = _ticks()
        K._state_updates(fw, buf, win)
        c2 = _ticks()
        for l in range(L):
            K._prior(fw.layers[l], buf.layers[l], win.d0[l], T, win.t0, fw.ex)
        c3 = _ticks()
        for l in range(L):
            K._kl_diag_gaussians(fw.layers[l], buf.layers[l], win.a, T, buf.kl, l)
        c4 = _ticks()
        K._output_reconstruction(fw, buf.layers[0].dT, win.x, T, buf.yT, buf.xb, buf.rec, win.pw, buf.recw)
        K._free_energy(buf.recw, buf.kl, win.w, T)
        c5 = _ticks()
        K._output_reconstruction_backward(buf.xb, win.x, T, buf.gy, win.pw)
        c6 = _ticks()
        for l in range(L):
            K._kl_backward_prior(buf.layers[l], win.w[l], T)
        c7 = _ticks()
        K._state_updates_backward(fw, buf, win)
        c8 = _ticks()
        for l in range(L):
            K._posterior_sample_z_backward(fw.layers[l], buf.layers[l], win.eps, win.w[l], T, buf.g)
        c9 = _ticks()
        K._adam(a, buf.g, m, v, it + 1, lr, T)
        c10 = _ticks()
        c = (c0, c1, c2, c3, c4, c5, c6, c7, c8, c9, c10)
        for k in range(10):
            ticks[k] += c[k + 1] - c[k]


def profile(window: "K.FastWindow", a, eps, x, state0, iterations: int = 50, repeats: int = 11) -> dict:
    """Each block's share of an ER iteration (the median over ``repeats`` of ``iterations``
    iterations from the same start), and the shares of the sequential recurrence, the
    time-parallel blocks and Adam."""
    shares = []
    for r in range(repeats + 1):
        ticks = np.zeros(len(BLOCKS), np.uint64)
        aa = np.array(a, dtype=window.fw.dtype)
        window.buf.m[:] = 0
        window.buf.v[:] = 0
        win = window.window(aa, eps, x, state0, False, (1.0, 1.0))
        _profiled_iterations(window.fw, window.buf, win, iterations, 0.03, ticks)
        if r:  # the first is the compile and warm-up
            shares.append(ticks / ticks.sum())
    s = np.median(np.array(shares), axis=0)
    s = s / s.sum()
    blocks = {name: float(x) for name, x in zip(BLOCKS, s)}
    seq = blocks["recurrence (forward)"] + blocks["recurrence (backward)"]
    return {"blocks": blocks, "recurrence": seq, "adam": blocks["Adam"], "time_parallel": 1.0 - seq - blocks["Adam"]}


kernel_cache.guard(globals())  # numba caches on this file alone: recompile when a source it imports changed
