"""Dinitz's bucket queue, the search kernel's open list where every reduced move cost is at
least a known width (:mod:`planner.search`, :meth:`planner.problem.GridProblem.queue`).

Bucket ``b`` holds the entries whose key lies in ``[b·Δ, (b + 1)·Δ)``. When no move's reduced
cost (its cost plus the change of the potential) is below Δ, no expansion puts an entry in its
own bucket or a lower one, so every entry of the lowest non-empty bucket is final when that
bucket is reached and is taken in any order (here last in, first out): no key comparisons.
Buckets are indexed by an absolute number ``b``, stored in a ring of ``ring`` (a power of two)
heads per side (``heads[side·ring + (b & (ring − 1))]``, -1 when empty), large enough that all
open keys of a side lie within one turn of the ring.

The entries are slots of one pool shared by both sides, the int32 array ``slots``: slot i is
``slots[2i]`` (the cell) and ``slots[2i + 1]`` (the next slot of its bucket, or of the free
list). Freed slots are reused first (the ones last touched), then the pool's unused tail.
"""

from __future__ import annotations

import numpy as np
from numba import njit


@njit(cache=True, nogil=True)
def lowest(heads, head, mask, low):
    """The lowest non-empty bucket at or above ``low`` of the side whose heads start at ``head``
    (the side has an entry)."""
    while heads[head + (low & mask)] < 0:
        low += 1
    return low


@njit(cache=True, nogil=True)
def take(slots, heads, at, free):
    """Remove the first entry of the bucket whose head is ``heads[at]``; returns (its cell, the
    new free list head)."""
    slot = heads[at]
    heads[at] = slots[2 * slot + 1]
    slots[2 * slot + 1] = free
    return slots[2 * slot], slot


@njit(cache=True, nogil=True)
def put(slots, heads, at, free, used, node):
    """Add ``node`` to the bucket whose head is ``heads[at]`` (the caller made room: a free slot
    or ``used < slots.size // 2``); returns (free list head, slots used)."""
    if free >= 0:
        slot = free
        free = slots[2 * slot + 1]
    else:
        slot = used
        used += 1
    slots[2 * slot] = node
    slots[2 * slot + 1] = heads[at]
    heads[at] = slot
    return free, used


@njit(cache=True, nogil=True)
def slots_grown(slots, keys, used):
    """The pool in an array twice as large (the first ``used`` slots kept), and the state's heap
    keys as large (unused by buckets, uninitialised: no page of it is touched), so that a later
    heap search on the state finds its two arrays of one size."""
    out = np.empty(2 * slots.size, dtype=np.int32)
    out[:2 * used] = slots[:2 * used]
    return out, np.empty(2 * keys.size, dtype=keys.dtype)


def ring_size(spread: float, delta: float) -> int:
    """Buckets of width ``delta`` a side needs when its open keys span at most ``spread``: the
    next power of two above ``spread / delta`` plus the two partly filled ends."""
    need = int(np.ceil(spread / delta)) + 3
    return 1 << (need - 1).bit_length()
