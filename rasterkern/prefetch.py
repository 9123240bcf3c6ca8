"""A cache hint for the kernels: start fetching an array element's cache line early.

The raster kernels walk their bins in an order memory does not follow: each triangle's records
(corners, planes, flags) are fetched when the triangle's turn comes, and the loads wait on
memory; setup and its first pass likewise read each face's vertices by index. :func:`prefetch`
lets a kernel ask for what it will read a few entries or faces ahead while it works on the ones
before (LLVM's ``llvm.prefetch``: on x86 a ``prefetcht0``).
"""

from __future__ import annotations

from llvmlite import ir
from numba import types
from numba.core import cgutils
from numba.extending import intrinsic


@intrinsic
def prefetch(typingctx, arr, index):
    """Ask the CPU to start fetching the cache line holding element ``index`` of the
    C-contiguous array ``arr`` (counted over all its elements) into every cache level. A hint
    only: it changes no value, and no address, valid or not, can fault."""
    if not isinstance(arr, types.Array) or not isinstance(index, types.Integer):
        return None

    def codegen(context, builder, signature, args):
        data = context.make_array(signature.args[0])(context, builder, args[0]).data
        byte_ptr = builder.bitcast(builder.gep(data, [args[1]]), ir.IntType(8).as_pointer())
        i32 = ir.IntType(32)
        fn = cgutils.get_or_insert_function(
            builder.module, ir.FunctionType(ir.VoidType(), [byte_ptr.type, i32, i32, i32]),
            "llvm.prefetch.p0i8")
        builder.call(fn, [byte_ptr, i32(0), i32(3), i32(1)])  # read, keep in all levels, data
        return context.get_dummy_value()

    return types.void(arr, index), codegen
