"""The core's measured compute roof, and an ER iteration's arithmetic, so that the ER kernel's
speed reads as a fraction of what this CPU can do (``bench pvrnn --json``'s ``roofline``).

- ``fma_peak(dtype)``: the sustained multiply-add rate of one core, probed with a compiled,
  register-resident loop of independent FMAs (``acc[j] = acc[j] * a + b`` over K accumulators,
  vectorised at the SIMD width numba compiles for this CPU, FMA contraction allowed). Several K
  are tried (too few accumulators leave the FMA units waiting on latency or are compiled to
  scalar code, too many spill registers); the best repeat of the best K is the peak. It is a
  measured roof, not the data sheet's: on a loaded or throttled core it is lower, which is the point of measuring it in the
  same run as the kernel.
- ``er_iteration_macs(config, T)``: the multiply-adds of one ER iteration (forward and backward
  with respect to A; Adam's element-wise update is not multiply-adds), counted from the
  model's sizes.
- ``cpu()``: the CPU model, its SIMD flags and numba's (LLVM's) target.
"""

from __future__ import annotations

import platform
import time

import numpy as np

# K tried by the probe. Measured on a Zen 3 core (AVX2, 16 vector registers): K = 52 doubles
# (13 registers of accumulators, 2 for a and b) reaches the FMA units' rate, K = 64 spills (half
# the rate), and K below about 50 is unrolled into scalar code; float32 peaks near K = 64-112.
ACCUMULATORS = (48, 52, 56, 60, 64, 96, 104, 112, 128)
PROBE_ITERATIONS = 1_000_000
SIMD_FLAGS = ("sse4_2", "avx", "avx2", "fma", "avx512f", "avx512dq", "avx512bw", "avx512vl", "avx512_vnni",
              "avx512_bf16", "amx_tile", "neon", "asimd", "sve")

_KERNELS: dict = {}


def _probe_kernel(K: int):
    """The compiled FMA loop over ``K`` accumulators (one per K, compiled on first use)."""
    if K not in _KERNELS:
        import numba as nb

        @nb.njit(fastmath={"contract"}, nogil=True)
        def kernel(n, a, b, init):
            acc = init.copy()  # distinct starting values: no two chains may be merged
            for _ in range(n):
                for j in range(K):
                    acc[j] = acc[j] * a + b
            return acc.sum()

        _KERNELS[K] = kernel
    return _KERNELS[K]


def fma_peak(dtype=np.float64, repeats: int = 7, iterations: int = PROBE_ITERATIONS,
             accumulators=ACCUMULATORS) -> dict:
    """One core's probed peak in ``dtype``: GFLOP/s (an FMA counts 2 flops), the best over
    ``repeats`` of the best accumulator count of ``accumulators``."""
    dt = np.dtype(dtype).type
    a, b = dt(0.999999), dt(1e-7)
    rates = {}
    for K in accumulators:
        k, init = _probe_kernel(K), (1.0 + 1e-3 * np.arange(K)).astype(dt)
        k(10, a, b, init)  # compile for this dtype
        best = min(_timed(k, iterations, a, b, init) for _ in range(repeats))
        rates[K] = 2.0 * K * iterations / best / 1e9
    K = max(rates, key=rates.get)
    return {"peak_gflops": rates[K], "accumulators": K, "gflops_by_accumulators": {str(k): v for k, v in rates.items()}}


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


def efficiency(macs: int, seconds: float, peak_gflops: float) -> dict:
    """Achieved GFLOP/s = 2 * macs / seconds / 1e9 and its fraction of the probed peak."""
    gflops = 2.0 * macs / seconds / 1e9
    return {"gflops": gflops, "fraction_of_peak": gflops / peak_gflops}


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
