"""One matrix-vector product for the fast path's sequential recurrence, written in LLVM vector
IR (a numba ``intrinsic``) so that its outputs stay in registers over the whole input loop.

``acc_vec_mat(v, M, out, n_in, n_out)`` is

    out[:n_out] += v[:n_in] @ M[:n_in, :n_out]

with exactly the operations, in exactly the order, of the plain loop it replaced (so the same
bits in float64 and float32): for each output i, four input rows per pass,

    out_i = out_i + (((M[j,i] v_j + M[j+1,i] v_{j+1}) + M[j+2,i] v_{j+2}) + M[j+3,i] v_{j+3}),

then the remaining rows one at a time, out_i = out_i + M[j,i] v_j; separate multiplies and adds
(no FMA contraction). The plain loop kept ``out`` in memory (LLVM cannot prove that it does not
alias ``M``), so every pass loaded and stored it; here a block of outputs is held in vector
registers from the first input row to the last: blocks of ``WIDE_VECTORS`` vectors while they
fit the outputs, then of 4, 2 and 1 vectors for what is left, then one output at a time. How
the outputs are split into blocks does not change any output's operations; wider blocks load
each input row's value fewer times (timed by `bench kernel`, docs/fast_path.md). Within a pass
the block's vectors are emitted side by side, row by row, so that their independent multiplies
stand next to each other for the core's scheduler; that too leaves each vector's operations
and their order as they were.

The vectors are as wide as the CPU's widest registers (``VECTOR_BYTES``): 512 bits (8 float64
or 16 float32 lanes) where it has AVX-512F, else 256 bits (AVX2). Each lane does its output's
operations alone, so the width changes no bit, only how many outputs one instruction serves
(on a Skylake-class Xeon with two 512-bit FMA units, where LLVM's default width is 256 bits,
the 512-bit product is the faster: docs/fast_path.md).
``make_acc_vec_mat(vector_bytes)`` builds the product for another width (the tests compare both
with the plain loop on every machine: LLVM splits a vector wider than the CPU's registers into
several, lane for lane).

``M`` may be stored in float32 while ``v`` and ``out`` are float64: each element is widened to
float64 as it is loaded, which is exact, so the result is bit for bit that of the float64
matrix (``fast.Weights.from_model``'s float32 storage: half the bytes to load, and a widening of
each element, which ``fast.compact_is_faster`` weighs on the core at hand). Measured in
docs/fast_path.md, "Where the time goes".

Beside it, the small LLVM pieces the fast path's other intrinsics share (``libm_exp``, ``fast``'s
float32 exp, ``bench/roofline``'s probe): ``splat``, ``bitcast`` and ``llvm_fma``.
"""

from __future__ import annotations

import llvmlite.binding as llvm
import numba
from llvmlite import ir
from numba import types
from numba.core import cgutils
from numba.extending import intrinsic

WIDE_VECTORS = 8   # vectors held at once where the outputs allow (8 registers of accumulators)


def host_vector_bytes() -> int:
    """The width of the vectors numba's target CPU holds in one register: 64 bytes with AVX-512F,
    else 32 (AVX2; LLVM splits a 32-byte vector into two on a CPU without AVX). The target's
    features are numba's (``NUMBA_CPU_FEATURES``), else the host's; a target CPU named without
    its features (``NUMBA_CPU_NAME`` alone, as for a portable cache) gets 32."""
    if numba.config.CPU_NAME and not numba.config.CPU_FEATURES:
        return 32
    features = numba.config.CPU_FEATURES or llvm.get_host_cpu_features().flatten()
    return 64 if "+avx512f" in features.split(",") else 32


VECTOR_BYTES = host_vector_bytes()


# A float's IEEE bits and back, as LLVM bitcasts (which vectorise): int32 <-> float32, int64 <-> float64.
_BITCASTS = {types.int32: (types.float32, ir.FloatType()), types.int64: (types.float64, ir.DoubleType()),
             types.float32: (types.int32, ir.IntType(32)), types.float64: (types.int64, ir.IntType(64))}


@intrinsic
def bitcast(typingctx, v):
    """The float whose IEEE bits are the integer ``v``, or the bits of the float ``v`` as an
    integer of its width (``_BITCASTS``)."""
    if v not in _BITCASTS:
        return None
    to, llvm_to = _BITCASTS[v]

    def codegen(context, builder, sig, args):
        return builder.bitcast(args[0], llvm_to)
    return to(v), codegen


def llvm_fma(builder, ty):
    """LLVM's fused multiply-add ``llvm.fma`` for ``ty`` (a float or double, or a vector of
    them): a * b + c rounded once; one instruction on a CPU with FMA, else libm's ``fma``."""
    elem = ty.element if isinstance(ty, ir.VectorType) else ty
    name = "f64" if isinstance(elem, ir.DoubleType) else "f32"
    if isinstance(ty, ir.VectorType):
        name = f"v{ty.count}{name}"
    return cgutils.get_or_insert_function(builder.module, ir.FunctionType(ty, [ty, ty, ty]), f"llvm.fma.{name}")


def splat(builder, vty, x):
    """A vector of ``vty`` with every lane ``x``."""
    u = ir.Constant(vty, ir.Undefined)
    v = builder.insert_element(u, x, ir.Constant(ir.IntType(32), 0))
    return builder.shuffle_vector(v, u, ir.Constant(ir.VectorType(ir.IntType(32), vty.count), [0] * vty.count))


def _typed(v, M, out, n_in, n_out) -> bool:
    arrays = (v, M, out)
    return (all(isinstance(a, types.Array) and a.layout == "C" for a in arrays)
            and (v.ndim, M.ndim, out.ndim) == (1, 2, 1)
            and v.dtype == out.dtype and v.dtype in (types.float32, types.float64)
            and M.dtype in (types.float32, v.dtype)
            and isinstance(n_in, types.Integer) and isinstance(n_out, types.Integer))


def make_acc_vec_mat(vector_bytes: int):
    """``acc_vec_mat`` with vectors of ``vector_bytes`` bytes (32 or 64)."""
    if vector_bytes not in (32, 64):
        raise ValueError(f"vector_bytes must be 32 or 64, not {vector_bytes!r}")

    @intrinsic
    def acc_vec_mat(typingctx, v, M, out, n_in, n_out):
        """out[:n_out] += v[:n_in] @ M[:n_in, :n_out] (C-contiguous arrays; see the module's doc)."""
        if not _typed(v, M, out, n_in, n_out):
            return None
        return types.void(v, M, out, n_in, n_out), lambda context, builder, sig, args: _codegen(
            context, builder, sig, args, vector_bytes)

    return acc_vec_mat


def _codegen(context, builder, sig, args, vector_bytes):
    """The product's LLVM IR for ``acc_vec_mat``'s ``args`` (v, M, out, n_in, n_out), vectors of
    ``vector_bytes`` bytes."""
    vt, Mt, ot, nit, nott = sig.args
    va = context.make_array(vt)(context, builder, args[0])
    Ma = context.make_array(Mt)(context, builder, args[1])
    oa = context.make_array(ot)(context, builder, args[2])
    n_in = context.cast(builder, args[3], nit, types.intp)
    n_out = context.cast(builder, args[4], nott, types.intp)
    ft, mt = context.get_data_type(ot.dtype), context.get_data_type(Mt.dtype)
    size, msize = context.get_abi_sizeof(ft), context.get_abi_sizeof(mt)
    lanes = vector_bytes // size
    vec, mvec = ir.VectorType(ft, lanes), ir.VectorType(mt, lanes)
    c = lambda k: ir.Constant(n_in.type, k)  # noqa: E731
    at = lambda p, i: builder.gep(p, [i])  # noqa: E731
    row_stride = builder.sdiv(cgutils.unpack_tuple(builder, Ma.strides, 2)[0], c(msize))
    vp, Mp, op = va.data, Ma.data, oa.data

    def m_vector(p):  # lanes of M from p, widened (exactly) where M is float32 and out float64
        x = builder.load(builder.bitcast(p, mvec.as_pointer()), align=msize)
        return builder.fpext(x, vec) if mt != ft else x

    def m_scalar(p):
        x = builder.load(p)
        return builder.fpext(x, ft) if mt != ft else x

    def row(j, i0):
        return at(Mp, builder.add(builder.mul(j, row_stride), i0))

    def blocks(start, count, n_vec):
        """``count`` blocks of ``n_vec`` vectors of outputs from output ``start``, each held in
        registers over the whole input loop."""
        width = n_vec * lanes
        acc = [cgutils.alloca_once(builder, vec) for _ in range(n_vec)]  # promoted to registers
        with cgutils.for_range(builder, count) as blk:
            i0 = builder.add(start, builder.mul(blk.index, c(width)))
            out_p = [builder.bitcast(at(op, builder.add(i0, c(k * lanes))), vec.as_pointer())
                     for k in range(n_vec)]
            for k in range(n_vec):
                builder.store(builder.load(out_p[k], align=size), acc[k])
            with cgutils.for_range(builder, n_quads) as quad:
                js = [builder.add(builder.mul(quad.index, c(4)), c(q)) for q in range(4)]
                vj = [splat(builder, vec, builder.load(at(vp, j))) for j in js]
                rows = [row(j, i0) for j in js]
                # the block's vectors side by side, row by row (independent work next to each
                # other for the core's scheduler); each vector's sum is the module doc's, in its order
                ts = [builder.fmul(m_vector(at(rows[0], c(k * lanes))), vj[0]) for k in range(n_vec)]
                for q in (1, 2, 3):
                    ps = [builder.fmul(m_vector(at(rows[q], c(k * lanes))), vj[q]) for k in range(n_vec)]
                    ts = [builder.fadd(t, pk) for t, pk in zip(ts, ps)]
                for k in range(n_vec):
                    builder.store(builder.fadd(builder.load(acc[k]), ts[k]), acc[k])
            with cgutils.for_range_slice(builder, builder.mul(n_quads, c(4)), n_in, c(1), inc=True) as (j, _):
                vj = splat(builder, vec, builder.load(at(vp, j)))
                r = row(j, i0)
                for k in range(n_vec):
                    prod = builder.fmul(m_vector(at(r, c(k * lanes))), vj)
                    builder.store(builder.fadd(builder.load(acc[k]), prod), acc[k])
            for k in range(n_vec):
                builder.store(builder.load(acc[k]), out_p[k], align=size)
        return builder.add(start, builder.mul(count, c(width)))

    n_quads = builder.sdiv(n_in, c(4))
    # blocks of WIDE_VECTORS vectors, then of half as many, and so on down to one vector, each
    # level over what the wider ones left (a length padded to fast.PAD = 32 leaves no tail)
    done, n_vec = c(0), WIDE_VECTORS
    while n_vec >= 1:
        done = blocks(done, builder.sdiv(builder.sub(n_out, done), c(n_vec * lanes)), n_vec)
        n_vec //= 2

    # outputs past the last whole block (none for padded lengths): the same operations, one at a time
    acc1 = cgutils.alloca_once(builder, ft)
    with cgutils.for_range_slice(builder, done, n_out, c(1), inc=True) as (i, _):
        builder.store(builder.load(at(op, i)), acc1)
        with cgutils.for_range(builder, n_quads) as quad:
            t = None
            for q in range(4):
                j = builder.add(builder.mul(quad.index, c(4)), c(q))
                prod = builder.fmul(m_scalar(at(row(j, c(0)), i)), builder.load(at(vp, j)))
                t = prod if t is None else builder.fadd(t, prod)
            builder.store(builder.fadd(builder.load(acc1), t), acc1)
        with cgutils.for_range_slice(builder, builder.mul(n_quads, c(4)), n_in, c(1), inc=True) as (j, _):
            prod = builder.fmul(m_scalar(at(row(j, c(0)), i)), builder.load(at(vp, j)))
            builder.store(builder.fadd(builder.load(acc1), prod), acc1)
        builder.store(builder.load(acc1), at(op, i))
    return context.get_dummy_value()


acc_vec_mat = make_acc_vec_mat(VECTOR_BYTES)
