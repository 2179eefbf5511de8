"""One matrix-vector product for the fast path's sequential recurrence, written in LLVM vector
IR (a numba ``intrinsic``) so that its outputs stay in registers over the whole input loop.

``acc_vec_mat(v, M, out, n_in, n_out)`` is

    out[:n_out] += v[:n_in] @ M[:n_in, :n_out]

with exactly the operations, in exactly the order, of the plain loop it replaced (so the same
bits in float64 and float32): for each output i, four input rows per pass,

    out_i = out_i + (((M[j,i] v_j + M[j+1,i] v_{j+1}) + M[j+2,i] v_{j+2}) + M[j+3,i] v_{j+3}),

then the remaining rows one at a time, out_i = out_i + M[j,i] v_j; separate multiplies and adds
(no FMA contraction). The plain loop kept ``out`` in memory (LLVM cannot prove that it does not
alias ``M``), so every pass loaded and stored it; here a block of outputs is held in 256-bit
vector registers (4 float64 or 8 float32 lanes) from the first input row to the last: blocks of
``WIDE_VECTORS`` vectors (32 float64 or 64 float32 outputs) while they fit the outputs, then
blocks of ``BLOCK`` = 32, then one output at a time. How the outputs are split into blocks does
not change any output's operations; wider blocks load each input row's value fewer times
(timed by `bench kernel`, docs/fast_path.md).

``M`` may be stored in float32 while ``v`` and ``out`` are float64: each element is widened to
float64 as it is loaded, which is exact, so the result is bit for bit that of the float64
matrix (``fast.Weights.from_model``'s float32 storage: half the bytes, so the weights stay in the
L1 cache). Measured in docs/fast_path.md, "Where the time goes".
"""

from __future__ import annotations

from llvmlite import ir
from numba import types
from numba.core import cgutils
from numba.extending import intrinsic

VECTOR_BYTES = 32  # one AVX2 register; LLVM splits or joins it for other targets (same operations)
BLOCK = 32         # outputs held in registers at once at least (= fast.PAD, so padded lengths need no tail)
WIDE_VECTORS = 8   # vectors held at once where the outputs allow: 32 float64 or 64 float32 outputs


def _splat(builder, vty, x):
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


@intrinsic
def acc_vec_mat(typingctx, v, M, out, n_in, n_out):
    """out[:n_out] += v[:n_in] @ M[:n_in, :n_out] (C-contiguous arrays; see the module's doc)."""
    if not _typed(v, M, out, n_in, n_out):
        return None
    sig = types.void(v, M, out, n_in, n_out)

    def codegen(context, builder, sig, args):
        vt, Mt, ot, nit, nott = sig.args
        va = context.make_array(vt)(context, builder, args[0])
        Ma = context.make_array(Mt)(context, builder, args[1])
        oa = context.make_array(ot)(context, builder, args[2])
        n_in = context.cast(builder, args[3], nit, types.intp)
        n_out = context.cast(builder, args[4], nott, types.intp)
        ft, mt = context.get_data_type(ot.dtype), context.get_data_type(Mt.dtype)
        size, msize = context.get_abi_sizeof(ft), context.get_abi_sizeof(mt)
        lanes = VECTOR_BYTES // size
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
                    vj = [_splat(builder, vec, builder.load(at(vp, j))) for j in js]
                    rows = [row(j, i0) for j in js]
                    for k in range(n_vec):
                        t = builder.fmul(m_vector(at(rows[0], c(k * lanes))), vj[0])
                        for q in (1, 2, 3):
                            t = builder.fadd(t, builder.fmul(m_vector(at(rows[q], c(k * lanes))), vj[q]))
                        builder.store(builder.fadd(builder.load(acc[k]), t), acc[k])
                with cgutils.for_range_slice(builder, builder.mul(n_quads, c(4)), n_in, c(1), inc=True) as (j, _):
                    vj = _splat(builder, vec, builder.load(at(vp, j)))
                    r = row(j, i0)
                    for k in range(n_vec):
                        prod = builder.fmul(m_vector(at(r, c(k * lanes))), vj)
                        builder.store(builder.fadd(builder.load(acc[k]), prod), acc[k])
                for k in range(n_vec):
                    builder.store(builder.load(acc[k]), out_p[k], align=size)
            return builder.add(start, builder.mul(count, c(width)))

        n_quads = builder.sdiv(n_in, c(4))
        # wide blocks of WIDE_VECTORS vectors, then blocks of BLOCK outputs for what is left
        wide = WIDE_VECTORS * lanes
        done = blocks(c(0), builder.sdiv(n_out, c(wide)), WIDE_VECTORS)
        if wide != BLOCK:
            done = blocks(done, builder.sdiv(builder.sub(n_out, done), c(BLOCK)), BLOCK // lanes)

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

    return sig, codegen
