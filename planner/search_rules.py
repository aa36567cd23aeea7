"""The search kernel's shared rules (:mod:`planner.search`): the layout of a state's
records and ``info`` slots, statuses and modes, the 8 moves, the unknown and lethal rule of an
entry, and the heuristic distances.

A *record* is one int64 per cell and side: the bits of the label ``g`` (a float64 >= 0, whose
bit pattern orders like its value) with its lowest :data:`MARK_BITS` bits replaced by the mark
(generation << GEN_SHIFT | CLOSED | move code). So a neighbour's label and mark are one read of
one cache line; ``g`` keeps 44 of its 52 mantissa bits (each label truncated by less than
2^-44 of itself: a path of K moves is labelled within K·2^-44 of its cost, far inside the 1e-9
relative the tests hold the optimum to)."""

from __future__ import annotations

import numpy as np
from llvmlite import ir
from numba import njit, types
from numba.core import cgutils
from numba.extending import intrinsic

# mark bits (the record's low byte): generation << GEN_SHIFT | CLOSED | move code
MARK_BITS = 8
MARK = (1 << MARK_BITS) - 1
LABEL = ~MARK
GEN_SHIFT = 5
CLOSED = 16
CODE = 15
FROM_START = 8
MAX_GEN = 2**3 - 1  # then the state's records are cleared (buffers.SearchState.begin)
# records per block flag (planner.search, buffers.clear_blocks: 64 int64 = 8 cache lines)
BLOCK_SHIFT = 6

# info[side, ·] slots of a SearchState; the status is info[0, STATUS]. With buckets
# (planner.buckets): LOW, each side's lowest possibly non-empty bucket; SLOTS, the pool's free
# list head (info[0, SLOTS], -1: none) and slots used (info[1, SLOTS])
SIZE, EXPANDED, STATUS, LOW, SLOTS = 0, 1, 2, 3, 4
# FULL: the kernel stopped before an expansion for want of room in the open lists (planner.search:
# its driver grows them and goes on; no caller sees it)
RUNNING, FOUND, EXHAUSTED, STOPPED, FULL = 0, 1, 2, 3, 4

# ``shared`` slots of a search on two threads (planner.two_threads): each side's published lower
# bound of its open keys, each side's best path met, and the stop flag (either side stopped)
SHARED_TOP, SHARED_BEST, SHARED_STOP = 0, 2, 4

# search modes: from the start to the goal; from the goal over the reversed moves (a cost-to-go
# field, side 0); both at once (side 0 forward, side 1 backward)
FORWARD, BACKWARD, BOTH = 0, 1, 2

# heuristic distance kinds
MANHATTAN, CHEBYSHEV, OCTILE = 0, 1, 2

SQRT2 = np.sqrt(2.0)

@njit(cache=True, nogil=True)
def moves():
    """(row steps, column steps, lengths) of the 8 moves, as arrays local to a kernel (a global
    array read in a loop costs a reference count per read)."""
    return (np.array([-1, 1, 0, 0, -1, -1, 1, 1]), np.array([0, 0, -1, 1, -1, 1, -1, 1]),
            np.array([1.0, 1.0, 1.0, 1.0, SQRT2, SQRT2, SQRT2, SQRT2]))


@njit(cache=True, nogil=True, inline="always")
def entry(value, unknown, lethal):
    """A costmap entry after the unknown and lethal rules (inf: blocked). Selects, not
    branches: unknown and lethal cells can lie anywhere."""
    x = np.float64(value)
    x = unknown if np.isnan(x) else x
    return np.inf if x >= lethal else x


@njit(cache=True, nogil=True, inline="always")
def distance(dr, dc, kind):
    """Heuristic distance of a cell ``dr`` rows and ``dc`` columns (both >= 0) away."""
    if kind == MANHATTAN:
        return np.float64(dr + dc)
    lo = min(dr, dc)
    hi = max(dr, dc)
    if kind == CHEBYSHEV:
        return np.float64(hi)
    return hi + (SQRT2 - 1.0) * lo


@intrinsic
def _float_bits(typingctx, value):
    """The bit pattern of a float64 as an int64 (a register move)."""
    def codegen(context, builder, signature, args):
        return builder.bitcast(args[0], context.get_value_type(types.int64))
    return types.int64(types.float64), codegen


@intrinsic
def _bits_float(typingctx, bits):
    """The float64 whose bit pattern is an int64."""
    def codegen(context, builder, signature, args):
        return builder.bitcast(args[0], context.get_value_type(types.float64))
    return types.float64(types.int64), codegen


@intrinsic
def prefetch(typingctx, array, index):
    """Ask the CPU to start loading the cache line of ``array[index]`` (an in-bounds index; no
    effect on any value: LLVM's ``llvm.prefetch``, read, high locality)."""
    def codegen(context, builder, signature, args):
        data = context.make_array(signature.args[0])(context, builder, args[0]).data
        byte_pointer = ir.IntType(8).as_pointer()
        function = cgutils.get_or_insert_function(
            builder.module, ir.FunctionType(ir.VoidType(), [byte_pointer] + [ir.IntType(32)] * 3), "llvm.prefetch.p0i8")
        read, locality, data_cache = (ir.Constant(ir.IntType(32), value) for value in (0, 3, 1))
        builder.call(function, [builder.bitcast(builder.gep(data, [args[1]]), byte_pointer), read, locality, data_cache])
        return context.get_dummy_value()
    return types.none(array, index), codegen


def _item_pointer(context, builder, signature, args):
    """The address of ``array[index]`` (a 1-D array, ``args`` (array, index)), index checked
    against the array's length where numba checks bounds (``NUMBA_BOUNDSCHECK=1``: an
    IndexError, as for a plain ``array[index]``; no check otherwise)."""
    array_type, index_type = signature.args[0], signature.args[1]
    array = context.make_array(array_type)(context, builder, args[0])
    index = context.cast(builder, args[1], index_type, types.intp)
    return cgutils.get_item_pointer(context, builder, array_type, array, [index], wraparound=False,
                                    boundscheck=context.enable_boundscheck)


@intrinsic
def relaxed_load(typingctx, array, index):
    """``array[index]`` (in bounds) read as one atomic load, relaxed (LLVM ``monotonic``: a plain
    move on x86-64): a value another thread may be writing is read whole, old or new."""
    def codegen(context, builder, signature, args):
        pointer = _item_pointer(context, builder, signature, args)
        return builder.load_atomic(pointer, "monotonic", array.dtype.bitwidth // 8)
    return array.dtype(array, index), codegen


@intrinsic
def relaxed_store(typingctx, array, index, value):
    """``array[index] = value`` (in bounds; ``value`` cast to the array's type) as one atomic
    store, relaxed: a thread reading it with :func:`relaxed_load` sees the old value or this one."""
    def codegen(context, builder, signature, args):
        pointer = _item_pointer(context, builder, signature, args)
        item = context.cast(builder, args[2], signature.args[2], array.dtype)
        builder.store_atomic(item, pointer, "monotonic", array.dtype.bitwidth // 8)
        return context.get_dummy_value()
    return types.none(array, index, value), codegen


@njit(cache=True, nogil=True, inline="always")
def record(label, mark):
    """The record of ``label`` (a float64 >= 0, truncated to its :data:`LABEL` bits) and ``mark``."""
    return (_float_bits(np.float64(label)) & LABEL) | mark


@njit(cache=True, nogil=True, inline="always")
def label_of(rec):
    """A record's label ``g`` (its mark bits zero)."""
    return _bits_float(rec & LABEL)


@njit(cache=True, nogil=True, inline="always")
def seen_in(rec, gen):
    """Whether a record is labelled by the search of generation ``gen``."""
    return ((rec & MARK) >> GEN_SHIFT) == gen


@njit(cache=True, nogil=True)
def closed_at(records, at, gen):
    """Whether the record ``records[at]`` is this generation's and closed."""
    rec = records[at]
    return seen_in(rec, gen) and (rec & CLOSED) != 0


@njit(cache=True, nogil=True)
def first_move(cost, stride, width, corner_cutting, unknown, lethal, move_dr, move_dc, start, k):
    """What the virtual start's move k costs (oriented cell_sum): ``c_k[s] + c_k[v]``, v the cell
    it enters (in the map: the caller checks), or inf when the move is blocked."""
    sr = start // width
    sc = start - sr * width
    if k >= 4 and not corner_cutting:
        if (np.isinf(entry(cost[((sr + move_dr[k]) * width + sc) * stride + k], unknown, lethal))
                or np.isinf(entry(cost[(sr * width + sc + move_dc[k]) * stride + k], unknown, lethal))):
            return np.inf
    v = (sr + move_dr[k]) * width + sc + move_dc[k]
    return (entry(cost[start * stride + (k & (stride - 1))], unknown, lethal)
            + entry(cost[v * stride + (k & (stride - 1))], unknown, lethal))
