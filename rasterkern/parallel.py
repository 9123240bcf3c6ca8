"""Running a kernel on Numba's threads, with the kernel compiled once and outside the parallel loop.

A kernel here is a plain ``@njit(nogil=True, _nrt=False)`` function whose first two arguments
are ``part`` and ``parts``: part p of n does its share of the work (the band or face groups,
chunks or range of vertices :func:`share` gives it, or groups dealt round-robin) and uses copy p
of any per-thread scratch, so which thread runs a part never changes what it writes.
:func:`run_parts` calls parts
0 .. n − 1, n = ``numba.get_num_threads()``, from a small parallel loop that calls the kernel
through its address.

Why not a ``prange`` loop in each kernel: Numba compiles a parallel loop's body into a function
of its own and then links and optimises it again at each level of the wrapper that hands it to
the threads, which made the cold compile of the large kernels two to three times as long as
compiling them once (``bench/NOTES.md``). Called through its address, a kernel is compiled (or
loaded from the disk cache) once, and the loop that calls it is small. The kernels do no
reference counting (``_nrt=False``: they allocate nothing, their scratch is passed in), which
in a plain function would cost an atomic increment and decrement per array per helper call.

Arguments: arrays and scalars (no nested tuples: Numba's parallel loop does not take them).
"""

from __future__ import annotations

import numba
import numpy as np
from llvmlite import ir
from numba import njit, prange, types
from numba._dispatcher import compute_fingerprint
from numba.core import callconv, cgutils
from numba.extending import intrinsic

# Options every part kernel is compiled with (see the module doc).
KERNEL_OPTIONS = dict(cache=True, nogil=True, error_model="numpy", _nrt=False)


@intrinsic
def _call_part(typingctx, address, part, parts, args):
    """Call the compiled kernel at ``address`` (int64) as kernel(part, parts, *args) through
    Numba's own calling convention; returns its status (0: returned normally)."""
    argtys = (types.int64, types.int64) + tuple(args.types)
    sig = types.int32(address, part, parts, args)

    def codegen(context, builder, signature, llargs):
        addr, p, n, tup = llargs
        values = [p, n] + [builder.extract_value(tup, i) for i in range(len(args.types))]
        conv = context.call_conv
        fnty = conv.get_function_type(types.none, argtys)
        fnptr = builder.inttoptr(addr, fnty.as_pointer())
        retty = conv.get_return_type(types.none).pointee
        ret = cgutils.alloca_once(builder, retty)
        builder.store(cgutils.get_null_value(retty), ret)
        excinfo = cgutils.alloca_once(builder, ir.PointerType(callconv.excinfo_t))
        real = [ret, excinfo] + list(conv._get_arg_packer(argtys).as_arguments(builder, values))
        return builder.call(fnptr, real)

    return sig, codegen


@njit(cache=True, parallel=True)
def _launch(address, parts, status, args):
    for p in prange(parts):
        status[p] = _call_part(address, np.int64(p), parts, args)


@njit(cache=True, error_model="numpy", inline="always")
def share(part, parts, n):
    """Part ``part`` of ``parts``' contiguous share [lo, hi) of range(n).

    A loop whose index goes straight into the arrays runs over ``range(np.uint64(lo),
    np.uint64(hi))``: Numba checks a signed index for a negative value at every access (a
    parallel loop's index is unsigned already), which made the vertex and first-pass loops
    15-25 % slower (bench/NOTES.md)."""
    return part * n // parts, (part + 1) * n // parts


_ADDRESSES: dict = {}


def _address(kernel, args: tuple) -> int:
    """The entry point of ``kernel`` compiled for (int64, int64, *the types of args), compiled
    (or loaded from the disk cache) the first time."""
    try:
        key = (kernel, compute_fingerprint(args))
    except Exception:  # a type Numba cannot fingerprint: type it in full
        key = (kernel, numba.typeof(args))
    found = _ADDRESSES.get(key)
    if found is None:
        sig = (types.int64, types.int64) + tuple(numba.typeof(args).types)
        kernel.compile(sig)
        cres = kernel.overloads[sig]
        found = cres.library.get_pointer_to_function(cres.fndesc.llvm_func_name)
        _ADDRESSES[key] = found
    return found


def run_parts(kernel, *args) -> None:
    """kernel(p, n, *args) for p = 0 .. n − 1 on n = ``numba.get_num_threads()`` threads (one
    part in this thread when n is 1). An exception a part raises is raised here."""
    parts = numba.get_num_threads()
    if parts == 1:
        kernel(0, 1, *args)
        return
    status = np.zeros(parts, np.int32)
    _launch(_address(kernel, args), np.int64(parts), status, args)
    if not status.any():
        return
    for p in np.flatnonzero(status):
        kernel(int(p), parts, *args)  # again, through the dispatcher, to raise its exception
        raise RuntimeError(f"{kernel.__name__} part {p} failed")  # pragma: no cover
