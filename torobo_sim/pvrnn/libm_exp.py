"""exp in float64, bit for bit the C library's, in code that numba inlines and vectorises: the
fast path's reference exp (``fast.LIBM``).

The reference numerics call the C library's ``exp``: every published figure was made with
glibc's on x86-64 (glibc 2.28 and later; on a CPU with FMA and AVX2 it runs its FMA build). That
exp is table-driven (Szabolcs Nagy's algorithm, shared by glibc, musl and Arm's
optimized-routines):

    x = k ln2/N + r,  k = round(x N / ln2),  |r| <= ln2 / (2N),  N = 2^7
    r = fma(k, -ln2_lo/N, fma(k, -ln2_hi/N, x))                   (ln2/N in two parts)
    2^(k/N) = 2^(k div N) * T[k mod N] * (1 + tail[k mod N])        (T: the nearest double)
    exp(x) ~= scale + scale * (tail + r + r^2 (C2 + r C3) + r^4 (C4 + r C5)),  scale = 2^(k/N)

evaluated with a fused multiply-add at each of the five places glibc's FMA build has one
(``exp_main``), for 2^-54 <= |x| < 512. Outside that range (tiny, huge, inf, NaN) glibc takes
other branches; this module calls the C library itself there (``is_special``), so those inputs
get its result whatever it is. The one exception is 0 (a padded row is full of zeros), where
``exp_main`` gives glibc's 1 + 0 = 1 itself.

Why not the C library's call everywhere. A call per element keeps every loop over an exp scalar:
the recurrence's tanh row (one exp per unit and step) was the largest block of the float64
recurrence that the products' vector registers (``simd.py``) do not touch. ``exp_row`` computes a
row of exps with vector instructions, 8 lanes in 512-bit registers where the CPU has AVX-512F
(4 in 256-bit ones), and loads the table entries lane by lane (LLVM does not vectorise the
table lookup into a gather on Skylake-class cores, where gathers are slow).

The table is computed here, not copied: T[i] = 2^(i/N) rounded to the nearest double and
tail[i] = (2^(i/N) - T[i]) / T[i] rounded to the nearest double, from 2^(i/N) to 80 decimal
digits. The constants are the algorithm's published ones. That the result is the C library's, bit
for bit, is a test (``tests/test_libm_exp.py``: 6 million inputs across the range, each table
entry many times, and the edges), not an assumption, and so is every log of the golden run.
On a machine whose C library computes exp otherwise (another libc, glibc before 2.28, or a CPU
without FMA, where glibc runs its build without FMA) the test says so, and this exp still gives
the published runs' bits, where a call to that C library would not.
"""

from __future__ import annotations

import math
from decimal import Decimal, localcontext
from fractions import Fraction

import numba as nb
import numpy as np
from llvmlite import ir
from numba import types
from numba.core import cgutils
from numba.extending import intrinsic

from torobo_sim import kernel_cache
from torobo_sim.pvrnn.simd import VECTOR_BYTES, bitcast, llvm_fma, splat

TABLE_BITS = 7
N = 1 << TABLE_BITS
INV_LN2_N = float.fromhex("0x1.71547652b82fep0") * N     # N / ln2
SHIFT = float.fromhex("0x1.8p52")                        # adding it rounds to an integer
NEG_LN2_HI_N = float.fromhex("-0x1.62e42fefa0000p-8")    # -ln2 / N, high part (k * it is exact)
NEG_LN2_LO_N = float.fromhex("-0x1.cf79abc9e3b3ap-47")   # -ln2 / N, low part
C2, C3, C4, C5 = (float.fromhex(h) for h in ("0x1.ffffffffffdbdp-2", "0x1.555555555543cp-3",
                                             "0x1.55555cf172b91p-5", "0x1.1111167a4d017p-7"))
# glibc's "special" inputs: the top 12 bits of |x| (its exponent) outside [top12(2^-54), top12(512))
_TOP_LO, _TOP_SPAN = 0x3C9, 0x408 - 0x3C9
_NUMERICS = dict(cache=True, fastmath=False, error_model="numpy", inline="always")
# functions with a branch are left for LLVM to inline: numba's own inliner, taking them into an
# overload, warns of variables out of scope (NumbaIRAssumptionWarning)
_BRANCHING = dict(cache=True, fastmath=False, error_model="numpy")


def table() -> np.ndarray:
    """tab[2i] = the bits of tail[i], tab[2i+1] = the bits of T[i] minus i << (52 - TABLE_BITS),
    i < N, as int64 (the layout ``exp_main`` indexes; see the module's doc)."""
    tab = np.empty(2 * N, np.int64)
    with localcontext() as ctx:
        ctx.prec = 80
        ln2 = Decimal(2).ln()
        for i in range(N):
            exact = Fraction((ln2 * i / N).exp())
            t = float(exact)  # correctly rounded
            tail = float((exact - Fraction(t)) / Fraction(t))
            tab[2 * i] = np.float64(tail).view(np.int64)
            tab[2 * i + 1] = np.float64(t).view(np.int64) - (i << (52 - TABLE_BITS))
    return tab


TAB = table()


@intrinsic
def _fma(typingctx, a, b, c):
    """a * b + c rounded once (``simd.llvm_fma``)."""
    if not (a == b == c == types.float64):
        return None

    def codegen(context, builder, sig, args):
        return builder.call(llvm_fma(builder, ir.DoubleType()), args)
    return types.float64(a, b, c), codegen


@nb.njit(**_NUMERICS)
def is_special(x):
    """Whether glibc's exp takes one of its other branches for ``x``: |x| < 2^-54, |x| >= 512, inf, NaN."""
    top = (bitcast(x) >> 52) & 0x7FF
    return ((top - _TOP_LO) & 0xFFFFFFFF) >= _TOP_SPAN  # an unsigned 32-bit comparison, as glibc's


@nb.njit(**_NUMERICS)
def exp_main(x):
    """exp(x) for 2^-54 <= |x| < 512, as glibc's FMA build computes it (the module's doc)."""
    kd = _fma(INV_LN2_N, x, SHIFT)
    ki = bitcast(kd)
    kd -= SHIFT
    r = _fma(kd, NEG_LN2_LO_N, _fma(kd, NEG_LN2_HI_N, x))
    idx = np.uint64(2 * (ki & (N - 1)))
    tail = bitcast(TAB[idx])
    scale = bitcast(TAB[idx + np.uint64(1)] + (ki << (52 - TABLE_BITS)))
    r2 = r * r
    tmp = _fma(r2 * r2, _fma(r, C5, C4), _fma(r2, _fma(r, C3, C2), tail + r))
    return _fma(scale, tmp, scale)


@nb.njit(**_BRANCHING)
def exp(x):
    """exp(x), bit for bit the C library's (its own call for the special inputs)."""
    if is_special(x):
        return math.exp(x)
    return exp_main(x)


def make_exp_blocks(vector_bytes: int):
    """``exp_blocks(x, out, n, c, tab)``: out[i] = exp(c x[i]) for i < n - n % L, L = vector_bytes / 8
    lanes at a time (``exp_row``'s vector part; ``tab`` is ``TAB``)."""
    if vector_bytes not in (32, 64):
        raise ValueError(f"vector_bytes must be 32 or 64, not {vector_bytes!r}")

    @intrinsic
    def exp_blocks(typingctx, x, out, n, c, tab):
        ok = (all(isinstance(a, types.Array) and a.layout == "C" and a.ndim == 1 for a in (x, out, tab))
              and x.dtype == out.dtype == c == types.float64 and tab.dtype == types.int64
              and isinstance(n, types.Integer))
        if not ok:
            return None
        return types.void(x, out, n, c, tab), lambda context, builder, sig, args: _exp_blocks_ir(
            context, builder, sig, args, vector_bytes // 8)

    return exp_blocks


def _exp_blocks_ir(context, builder, sig, args, L):
    """``exp_blocks``' LLVM IR, vectors of L float64 lanes: ``exp_main`` lane by lane, with the
    same operations, then the C library's exp for the special lanes."""
    xa, oa, ta = (context.make_array(sig.args[k])(context, builder, args[k]) for k in (0, 1, 4))
    n = context.cast(builder, args[2], sig.args[2], types.intp)
    d, i64 = ir.DoubleType(), ir.IntType(64)
    vd, vi = ir.VectorType(d, L), ir.VectorType(i64, L)
    fma = llvm_fma(builder, vd)
    exp1 = cgutils.get_or_insert_function(builder.module, ir.FunctionType(d, [d]), "llvm.exp.f64")
    cd = lambda v: splat(builder, vd, ir.Constant(d, v))  # noqa: E731
    ci = lambda v: splat(builder, vi, ir.Constant(i64, v))  # noqa: E731
    lane = lambda k: ir.Constant(ir.IntType(32), k)  # noqa: E731
    cx = splat(builder, vd, args[3])
    blocks = builder.sdiv(n, ir.Constant(n.type, L))
    with cgutils.for_range(builder, blocks) as blk:
        i0 = builder.mul(blk.index, ir.Constant(n.type, L))
        xp = builder.bitcast(builder.gep(xa.data, [i0]), vd.as_pointer())
        op = builder.bitcast(builder.gep(oa.data, [i0]), vd.as_pointer())
        x = builder.fmul(builder.load(xp, align=8), cx)  # the same product as the scalar c * x
        kd = builder.call(fma, [cd(INV_LN2_N), x, cd(SHIFT)])
        ki = builder.bitcast(kd, vi)
        kd = builder.fsub(kd, cd(SHIFT))
        r = builder.call(fma, [kd, cd(NEG_LN2_LO_N), builder.call(fma, [kd, cd(NEG_LN2_HI_N), x])])
        idx = builder.shl(builder.and_(ki, ci(N - 1)), ci(1))
        tail, sbits = ir.Constant(vi, ir.Undefined), ir.Constant(vi, ir.Undefined)
        for k in range(L):  # the table, lane by lane
            j = builder.extract_element(idx, lane(k))
            tail = builder.insert_element(tail, builder.load(builder.gep(ta.data, [j])), lane(k))
            j1 = builder.add(j, ir.Constant(i64, 1))
            sbits = builder.insert_element(sbits, builder.load(builder.gep(ta.data, [j1])), lane(k))
        scale = builder.bitcast(builder.add(sbits, builder.shl(ki, ci(52 - TABLE_BITS))), vd)
        tail = builder.bitcast(tail, vd)
        r2 = builder.fmul(r, r)
        inner = builder.call(fma, [r2, builder.call(fma, [r, cd(C3), cd(C2)]), builder.fadd(tail, r)])
        tmp = builder.call(fma, [builder.fmul(r2, r2), builder.call(fma, [r, cd(C5), cd(C4)]), inner])
        res = builder.call(fma, [scale, tmp, scale])
        # the special inputs (is_special): the C library's own exp, lane by lane
        top = builder.and_(builder.lshr(builder.bitcast(x, vi), ci(52)), ci(0x7FF))
        special = builder.icmp_unsigned(">=", builder.and_(builder.sub(top, ci(_TOP_LO)), ci(0xFFFFFFFF)), ci(_TOP_SPAN))
        # but not 0 (a padded row's zeros): exp_main(+-0) is 1, as the C library's 1 + x
        special = builder.and_(special, builder.fcmp_unordered("!=", x, cd(0.0)))
        any_special = builder.icmp_unsigned("!=", builder.bitcast(special, ir.IntType(L)), ir.Constant(ir.IntType(L), 0))
        slot = cgutils.alloca_once_value(builder, res)
        with builder.if_then(any_special, likely=False):
            for k in range(L):
                with builder.if_then(builder.extract_element(special, lane(k))):
                    v = builder.call(exp1, [builder.extract_element(x, lane(k))])
                    builder.store(builder.insert_element(builder.load(slot), v, lane(k)), slot)
        builder.store(builder.load(slot), op, align=8)
    return context.get_dummy_value()


_exp_blocks = make_exp_blocks(VECTOR_BYTES)


@nb.njit(**_BRANCHING)
def exp_row(x, out, n, c):
    """out[i] = exp(c * x[i]) for i < n, bit for bit ``exp(c * x[i])`` (the C library's); ``out``
    may be ``x``. Vectors of ``simd.VECTOR_BYTES`` bytes, the last n mod L elements one by one."""
    _exp_blocks(x, out, n, c, TAB)
    for i in range(n - n % (VECTOR_BYTES // 8), n):
        out[i] = exp(c * x[i])


kernel_cache.guard(globals())  # numba caches on this file alone: recompile when a source it imports changed
