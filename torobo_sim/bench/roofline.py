"""The core's measured compute roof, and an ER iteration's arithmetic, so that the ER kernel's
speed reads as a fraction of what this CPU can do (``bench pvrnn --json``'s ``roofline``).

- ``fma_peak(dtype)``: the sustained multiply-add rate of one core, probed with a compiled,
  register-resident loop of independent vector FMAs (``acc_k = fma(acc_k, a, b)`` over K vector
  accumulators, written in LLVM vector IR so that the vector width is the probe's, not the
  vectoriser's). Every width the CPU has is probed: 256 bits (AVX2), and 512 bits where it
  has AVX-512F (LLVM's own vectoriser stays at 256 bits on such cores, and a Skylake-class
  core with two 512-bit FMA units does nearly twice as much at 512). The peak is the best rate
  of any width and K: too few accumulators leave the FMA units waiting on latency, too many
  spill registers. It is a measured roof, not the data sheet's: on a loaded or throttled core it
  is lower (and AVX-512's lower clock is in it), which is the point of measuring it in the same
  run as the kernel.
- the **multiply-then-add roof** beside it: the same loop with a separate multiply and add
  (``acc_k = acc_k * a + b``, rounded twice). The float64 reference numerics may not fuse the
  two (a fused multiply-add rounds once, so it changes the bits), so this is the roof of
  every bit-exact kernel here. On a core whose FMA units also do every plain multiply and add
  (Skylake) it is about half the FMA peak.
- ``er_iteration_macs(config, T)``: the multiply-adds of one ER iteration (forward and backward
  with respect to A; Adam's element-wise update is not multiply-adds), counted from the
  model's sizes.
- ``cpu()``: the CPU model, its SIMD flags and numba's (LLVM's) target.
"""

from __future__ import annotations

import platform
import time

import numpy as np
from llvmlite import ir
from numba import types
from numba.core import cgutils
from numba.extending import intrinsic

from torobo_sim.pvrnn.simd import host_vector_bytes, llvm_fma, splat

# K (vector registers of accumulators) tried by the probe: an FMA's latency (4-5 cycles) times
# the FMA units (2) needs 8-10 in flight; AVX2 has 16 registers and AVX-512 32, so the larger K
# spill on the one and not the other
ACCUMULATORS = (8, 10, 12, 16, 20, 24)
PROBE_ITERATIONS = 1_000_000
SIMD_FLAGS = ("sse4_2", "avx", "avx2", "fma", "avx512f", "avx512dq", "avx512bw", "avx512vl", "avx512_vnni",
              "avx512_bf16", "amx_tile", "neon", "asimd", "sve")

_KERNELS: dict = {}


def widths() -> tuple:
    """The vector widths probed, in bytes: 32, and 64 where numba's target has AVX-512F."""
    return (32, 64) if host_vector_bytes() == 64 else (32,)


def _probe_kernel(vector_bytes: int, K: int, fused: bool):
    """The compiled loop over ``K`` vector accumulators of ``vector_bytes`` bytes, FMAs or a
    multiply then an add (one kernel per combination, compiled on first use)."""
    key = (vector_bytes, K, fused)
    if key not in _KERNELS:
        import numba as nb

        @intrinsic
        def chains(typingctx, n, a):
            def codegen(context, builder, sig, args):
                ft = context.get_data_type(sig.args[1])
                lanes = vector_bytes // context.get_abi_sizeof(ft)
                vt = ir.VectorType(ft, lanes)
                fma = llvm_fma(builder, vt)
                av = splat(builder, vt, args[1])
                bv = splat(builder, vt, builder.fmul(args[1], ir.Constant(ft, 1e-7)))
                accs = [cgutils.alloca_once(builder, vt) for _ in range(K)]  # promoted to registers
                for k, p in enumerate(accs):  # distinct starting values: no two chains may be merged
                    builder.store(splat(builder, vt, ir.Constant(ft, 1.0 + 1e-3 * k)), p)
                with cgutils.for_range(builder, args[0]):
                    for p in accs:
                        x = builder.load(p)
                        builder.store(builder.call(fma, [x, av, bv]) if fused
                                      else builder.fadd(builder.fmul(x, av), bv), p)
                total = ir.Constant(ft, 0.0)
                for p in accs:
                    total = builder.fadd(total, builder.extract_element(builder.load(p), ir.Constant(ir.IntType(32), 0)))
                return total
            return a(types.intp, a), codegen

        @nb.njit(nogil=True)
        def kernel(n, a):
            return chains(n, a)

        _KERNELS[key] = kernel
    return _KERNELS[key]


def fma_peak(dtype=np.float64, repeats: int = 7, iterations: int = PROBE_ITERATIONS,
             accumulators=ACCUMULATORS) -> dict:
    """One core's probed peak in ``dtype``: GFLOP/s (an FMA counts 2 flops), the best over
    ``repeats`` of the best width and accumulator count; beside it the best multiply-then-add
    rate (the bit-exact kernels' roof), and both per width."""
    dt = np.dtype(dtype)
    a = dt.type(0.999999)
    by_width = {}
    for vb in widths():
        lanes = vb // dt.itemsize
        row = {}
        for fused, name in ((True, "fma"), (False, "mul_add")):
            rates = {}
            for K in accumulators:
                k = _probe_kernel(vb, K, fused)
                k(10, a)  # compile for this dtype
                best = min(_timed(k, iterations, a) for _ in range(repeats))
                rates[K] = 2.0 * K * lanes * iterations / best / 1e9
            K = max(rates, key=rates.get)
            row[f"{name}_gflops"], row[f"{name}_accumulators"] = rates[K], K
        by_width[str(8 * vb)] = row
    width = max(by_width, key=lambda w: by_width[w]["fma_gflops"])
    return {"peak_gflops": by_width[width]["fma_gflops"], "width_bits": int(width),
            "accumulators": by_width[width]["fma_accumulators"],
            "mul_add_gflops": max(r["mul_add_gflops"] for r in by_width.values()), "by_width": by_width}


def _timed(kernel, *args) -> float:
    t = time.perf_counter()
    kernel(*args)
    return time.perf_counter() - t


def er_iteration_macs(config, T: int) -> dict:
    """Multiply-adds of one ER iteration over a T-step window, from the model's sizes
    (d_l units, z_l latents, x outputs; the other layer's d feeds each layer's drive):

        forward  = T * (sum_l d_l (d_l + z_l + d_other)  +  sum_l 2 z_l d_l  +  x d_1)
        backward = forward                     (each product's transpose, gradient w.r.t. A only)
        total    = forward + backward

    The element-wise work (tanh, exp, the KL terms, Adam over A's T x 2 sum_l z_l values) is
    O(T (d + z)) and is left out: it is not multiply-adds."""
    d, z, x = tuple(config.d_sizes), tuple(config.z_sizes), int(config.out_dim)
    drive = sum(d[l] * (d[l] + z[l] + d[1 - l]) for l in range(2))
    prior = sum(2 * z[l] * d[l] for l in range(2))
    forward = T * (drive + prior + x * d[0])
    return {"forward": forward, "backward": forward, "total": 2 * forward,
            "per_step": {"recurrence": drive, "prior": prior, "output": x * d[0]}}


def efficiency(macs: int, seconds: float, peak_gflops: float, mul_add_gflops: float | None = None) -> dict:
    """Achieved GFLOP/s = 2 * macs / seconds / 1e9, its fraction of the probed peak and, given
    the multiply-then-add roof, its fraction of that."""
    gflops = 2.0 * macs / seconds / 1e9
    out = {"gflops": gflops, "fraction_of_peak": gflops / peak_gflops}
    if mul_add_gflops:
        out["fraction_of_mul_add_roof"] = gflops / mul_add_gflops
    return out


def cpu() -> dict:
    """The CPU model, its SIMD flags (of ``SIMD_FLAGS``) and numba's target."""
    model, flags = platform.processor() or platform.machine(), set()
    try:
        with open("/proc/cpuinfo") as f:
            for line in f:
                key, _, val = line.partition(":")
                key = key.strip()
                if key == "model name":
                    model = val.strip()
                elif key in ("flags", "Features") and not flags:
                    flags = set(val.split())
    except OSError:
        pass
    import llvmlite.binding as llvm
    import numba

    target = llvm.get_host_cpu_name()
    if numba.config.CPU_NAME:
        target = f"{numba.config.CPU_NAME} (NUMBA_CPU_NAME)"
    return {"model": model, "simd_flags": " ".join(f for f in SIMD_FLAGS if f in flags), "numba_target": target,
            "numba": numba.__version__}
