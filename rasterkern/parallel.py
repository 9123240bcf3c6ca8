"""Running a kernel on Numba's threads, with the kernel compiled once and outside any parallel loop.

A kernel here is a plain ``@njit(nogil=True, _nrt=False)`` function whose first two arguments
are ``part`` and ``parts``: part p of n does its share of the work and uses copy p of any
per-thread scratch, so which thread runs a part never changes what it writes.
:func:`run_parts` calls parts 0 .. n − 1, n = ``numba.get_num_threads()``, on the threads of
Numba's threading layer, calling the kernel through its address. A part's share is either
fixed in advance (the range :func:`share` gives it, or groups dealt round-robin) or claimed
as it goes: :func:`run_claiming` passes a counter from which each part takes the next band,
block or chunk when it finishes one (:func:`take_next`), so a part that starts late or is held
up by another process takes fewer, and the others do not wait for it. Each piece writes what
depends on it alone.

Why not a ``prange`` loop in each kernel: Numba compiles a parallel loop's body into a function
of its own and then links and optimises it again at each level of the wrapper that hands it to
the threads, which made the cold compile of the large kernels two to three times as long as
compiling them once (``bench/NOTES.md``). Called through its address, a kernel is compiled (or
loaded from the disk cache) once. Nor a ``prange`` loop that calls the kernel: Numba's
parallel-loop passes took 0.25–0.9 s to compile each such loop, one per argument signature;
the launcher here is a small serial function that hands a callback to the threading layer's
``numba_parallel_for`` (the entry point Numba's own parallel loops call), ~0.1 s to compile.
The kernels do no reference counting (``_nrt=False``: they allocate nothing, their scratch is
passed in), which in a plain function would cost an atomic increment and decrement per array
per helper call.

Arguments: arrays and scalars.
"""

from __future__ import annotations

import contextlib
import threading

import numba
import numpy as np
from llvmlite import ir
from numba import njit, types
from numba._dispatcher import compute_fingerprint
from numba.core import callconv, cgutils
from numba.extending import intrinsic

# Options every part kernel is compiled with (see the module doc).
KERNEL_OPTIONS = dict(cache=True, nogil=True, error_model="numpy", _nrt=False)


def _emit_call_part(context, builder, address, part, parts, argtys, values):
    """Emit kernel(part, parts, *values) for the compiled kernel at ``address`` (an i64),
    through Numba's own calling convention; returns its status (an i32, 0: returned
    normally)."""
    conv = context.call_conv
    fnty = conv.get_function_type(types.none, argtys)
    fnptr = builder.inttoptr(address, fnty.as_pointer())
    retty = conv.get_return_type(types.none).pointee
    ret = cgutils.alloca_once(builder, retty)
    builder.store(cgutils.get_null_value(retty), ret)
    excinfo = cgutils.alloca_once(builder, ir.PointerType(callconv.excinfo_t))
    packed = list(conv._get_arg_packer(argtys).as_arguments(builder, [part, parts] + values))
    return builder.call(fnptr, [ret, excinfo] + packed)


_I8P = ir.IntType(8).as_pointer()
_I64 = ir.IntType(64)
_I32 = ir.IntType(32)


@intrinsic
def _run_on_threads(typingctx, address, parts, status, args):
    """Run kernel(p, parts, *args), p = 0 .. parts − 1, on the threading layer's threads: its
    ``numba_parallel_for`` (what Numba's own parallel loops call) takes one "array", the int32
    ``status`` (one element per part: where part p stores its status), and a callback defined
    here, which finds p from the element's address and calls the kernel at ``address``
    (int64) with the arguments it reads from a block on this function's stack."""
    argtys = (types.int64, types.int64) + tuple(args.types)
    sig = types.void(address, parts, status, args)

    def codegen(context, builder, signature, llargs):
        addr, n, status_arr, tup = llargs
        module = builder.module
        tuple_llty = context.get_value_type(args)
        block_ty = ir.LiteralStructType([_I64, _I64, _I8P, tuple_llty])
        status_base = builder.bitcast(
            context.make_array(status)(context, builder, status_arr).data, _I8P)
        block = cgutils.alloca_once(builder, block_ty)
        for i, value in enumerate((addr, n, status_base, tup)):
            builder.store(value, cgutils.gep_inbounds(builder, block, 0, i))

        # the callback: void (char **args, intp *dims, intp *steps, void *data), called with
        # args[0] at the first status element of a run of dims[0] (omp: one part a call;
        # workqueue and tbb: a chunk of parts)
        callback_ty = ir.FunctionType(ir.VoidType(), [_I8P.as_pointer(), _I64.as_pointer(),
                                                      _I64.as_pointer(), _I8P])
        name = module.get_unique_name("rasterkern_parts_callback")
        callback = ir.Function(module, callback_ty, name=name)
        callback.linkage = "internal"
        cb = ir.IRBuilder(callback.append_basic_block("entry"))
        c_args, c_dims, c_steps, c_data = callback.args
        c_block = cb.bitcast(c_data, block_ty.as_pointer())
        c_addr = cb.load(cgutils.gep_inbounds(cb, c_block, 0, 0))
        c_parts = cb.load(cgutils.gep_inbounds(cb, c_block, 0, 1))
        c_base = cb.ptrtoint(cb.load(cgutils.gep_inbounds(cb, c_block, 0, 2)), _I64)
        c_tup = cb.load(cgutils.gep_inbounds(cb, c_block, 0, 3))
        values = [cb.extract_value(c_tup, i) for i in range(len(args.types))]
        first = cb.ptrtoint(cb.load(c_args), _I64)
        count = cb.load(c_dims)
        step = cb.load(c_steps)
        with cgutils.for_range(cb, count) as loop:
            where = cb.add(first, cb.mul(loop.index, step))
            part = cb.udiv(cb.sub(where, c_base), _I64(4))
            rc = _emit_call_part(context, cb, c_addr, part, c_parts, argtys, values)
            cb.store(rc, cb.inttoptr(where, _I32.as_pointer()))
        cb.ret_void()

        parallel_for_ty = ir.FunctionType(ir.VoidType(), [_I8P] * 5 + [_I64] * 3)
        parallel_for = cgutils.get_or_insert_function(module, parallel_for_ty,
                                                      "numba_parallel_for")
        arrays = cgutils.alloca_once(builder, _I8P)
        builder.store(status_base, arrays)
        dims = cgutils.alloca_once(builder, _I64)
        builder.store(n, dims)
        steps = cgutils.alloca_once(builder, _I64)
        builder.store(_I64(4), steps)
        builder.call(parallel_for, [builder.bitcast(callback, _I8P),
                                    builder.bitcast(arrays, _I8P),
                                    builder.bitcast(dims, _I8P),
                                    builder.bitcast(steps, _I8P),
                                    builder.bitcast(block, _I8P),
                                    _I64(0), _I64(1), n])
        return context.get_dummy_value()

    return sig, codegen


@njit(cache=True, nogil=True)
def _launch(address, parts, status, args):
    _run_on_threads(address, parts, status, args)


@intrinsic
def take_next(typingctx, counter):
    """Atomically add 1 to ``counter[0]`` (a C-contiguous int64 array) and return its value
    before: the next unclaimed piece of work, for parts that claim pieces as they go. Each
    value is handed out once, to whichever part asks first; what a piece writes must depend on
    the piece only, never on the part that took it."""
    if not (isinstance(counter, types.Array) and counter.dtype == types.int64):
        return None

    def codegen(context, builder, signature, args):
        data = context.make_array(signature.args[0])(context, builder, args[0]).data
        # (monotonic: the counter orders nothing but itself; the pieces share no data)
        return builder.atomic_rmw("add", data, _I64(1), "monotonic")

    return types.int64(counter), codegen


@njit(cache=True, error_model="numpy", inline="always")
def take_block(counter, block, n):
    """The next unclaimed block of ``block`` items out of range(n), [lo, hi), claimed from
    ``counter`` (:func:`take_next`); lo >= hi once every block is taken."""
    lo = take_next(counter) * block
    return lo, min(lo + block, n)


@njit(cache=True, error_model="numpy", inline="always")
def share(part, parts, n):
    """Part ``part`` of ``parts``' contiguous share [lo, hi) of range(n).

    A loop whose index goes straight into the arrays runs over ``range(np.uint64(lo),
    np.uint64(hi))``: Numba checks a signed index for a negative value at every access (a
    parallel loop's index is unsigned already), which made the vertex and first-pass loops
    15-25 % slower (bench/NOTES.md)."""
    return part * n // parts, (part + 1) * n // parts


_ADDRESSES: dict = {}
_THREADS_READY = False
# Held around each launch where the threading layer is Numba's workqueue, which aborts the
# process when two Python threads launch at once ("Concurrent access has been detected"); the
# OpenMP and TBB layers take launches from several threads, and launch without it.
_LAUNCH_LOCK: threading.Lock | contextlib.nullcontext = contextlib.nullcontext()


def _start_threads() -> None:
    """Start Numba's threading layer (which makes its ``numba_parallel_for`` known to the JIT
    linker); Numba itself does this the first time it compiles a parallel loop."""
    global _THREADS_READY, _LAUNCH_LOCK
    from numba.np.ufunc.parallel import _launch_threads
    _launch_threads()
    if numba.threading_layer() == "workqueue":
        _LAUNCH_LOCK = threading.Lock()
    _THREADS_READY = True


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


def _launch_parts(kernel, parts: int, args: tuple) -> np.ndarray:
    """kernel(p, parts, *args) for p = 0 .. parts − 1 on the threading layer's threads; the
    parts' statuses ((parts,) int32, 0 where a part returned normally)."""
    if not _THREADS_READY:
        _start_threads()
    status = np.full(parts, -1, np.int32)
    address = _address(kernel, args)
    with _LAUNCH_LOCK:
        _launch(address, np.int64(parts), status, args)
    return status


def run_parts(kernel, *args) -> None:
    """kernel(p, n, *args) for p = 0 .. n − 1 on n = ``numba.get_num_threads()`` threads (one
    part in this thread when n is 1). An exception a part raises is raised here."""
    parts = numba.get_num_threads()
    if parts == 1:
        kernel(0, 1, *args)
        return
    status = _launch_parts(kernel, parts, args)
    if not status.any():
        return
    for p in np.flatnonzero(status):
        kernel(int(p), parts, *args)  # again, through the dispatcher, to raise its exception
        raise RuntimeError(f"{kernel.__name__} part {p} failed")  # pragma: no cover


def run_claiming(kernel, *args) -> None:
    """:func:`run_parts` for a kernel whose parts claim their pieces of work as they go:
    kernel(p, n, counter, *args), ``counter`` a fresh (1,) int64 zero that the parts take the
    next piece from (:func:`take_next`). An exception a part raises is raised here (the whole
    kernel runs again in this thread to raise it: which part took the failing piece is not
    known)."""
    counter = np.zeros(1, np.int64)
    parts = numba.get_num_threads()
    if parts == 1:
        kernel(0, 1, counter, *args)
        return
    status = _launch_parts(kernel, parts, (counter,) + args)
    if not status.any():
        return
    counter[0] = 0
    kernel(0, 1, counter, *args)  # through the dispatcher, to raise the exception
    raise RuntimeError(f"{kernel.__name__} failed")  # pragma: no cover
