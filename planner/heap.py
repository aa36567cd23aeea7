"""The open lists of the search kernel (:mod:`planner.search`): d-ary min-heaps with lazy
deletion in flat arrays ``hnode``/``hkey``, one per side (side 0 from 0, side 1 from the
middle: ``base``)."""

from __future__ import annotations

import numpy as np
from numba import njit

# Children per heap node: the open list stays small (about the search front), so a wide heap
# has few levels and its children side by side in memory (8 measured faster than 2 and 4).
ARITY = 8




@njit(cache=True, nogil=True)
def push(hnode, hkey, base, size, node, key):
    """Insert ``node`` with ``key``; returns the new size (the caller made room)."""
    slot = size
    while slot > 0:
        parent = (slot - 1) // ARITY
        parent_key = hkey[base + parent]
        if parent_key <= key:
            break
        hnode[base + slot] = hnode[base + parent]
        hkey[base + slot] = parent_key
        slot = parent
    hnode[base + slot] = node
    hkey[base + slot] = key
    return size + 1


@njit(cache=True, nogil=True)
def pop(hnode, hkey, base, size):
    """Remove the minimum; returns it and the new size."""
    top = hnode[base]
    size -= 1
    if size > 0:
        node = hnode[base + size]
        key = hkey[base + size]
        slot = 0
        while True:
            first = ARITY * slot + 1
            if first >= size:
                break
            best = first
            best_key = hkey[base + first]
            for child in range(first + 1, min(first + ARITY, size)):
                child_key = hkey[base + child]
                if child_key < best_key:
                    best_key = child_key
                    best = child
            if key <= best_key:
                break
            hnode[base + slot] = hnode[base + best]
            hkey[base + slot] = best_key
            slot = best
        hnode[base + slot] = node
        hkey[base + slot] = key
    return top, size


@njit(cache=True, nogil=True)
def grown(hnode, hkey, size_0, size_1):
    """The open lists in arrays twice as large (side 1 moved to the new middle)."""
    half = hnode.size // 2
    nodes = np.empty(4 * half, dtype=np.int32)
    keys = np.empty(4 * half, dtype=np.float64)
    nodes[:size_0] = hnode[:size_0]
    keys[:size_0] = hkey[:size_0]
    nodes[2 * half:2 * half + size_1] = hnode[half:half + size_1]
    keys[2 * half:2 * half + size_1] = hkey[half:half + size_1]
    return nodes, keys
