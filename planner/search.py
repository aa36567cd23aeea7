"""The compiled best-first search (Dijkstra / A*) on a padded flat grid (see :mod:`planner.grid`).

One kernel serves both objectives, both connectivities, with or without corner cutting,
unoriented and oriented costmaps (one cost per cell, or 8 per cell: the cost of each move
direction, ``cost[8·v + k]``), and Dijkstra (heuristic scale 0) or A* (scale = cheapest cost). The open list is an 8-ary
min-heap with decrease-key: ``pos[v]`` is v's slot in the heap or ``CLOSED``, so the heap
never holds more than one entry per cell and its memory is bounded (int32 + float64 per
cell). Paths are recorded as one byte per cell: the direction each cell was reached from.

The kernel is resumable: it stops after ``budget`` expansions with ``state[STATUS] == RUNNING``
and continues where it left off when called again with the same arrays. The caller checks the
time limit between calls (numba cannot read a clock in nopython mode without uncacheable
ctypes globals).
"""

from __future__ import annotations

import numpy as np
from numba import njit

CLOSED = -1

# state[] slots
HEAP_SIZE, EXPANDED, STATUS = 0, 1, 2
RUNNING, FOUND, EXHAUSTED = 0, 1, 2

# heuristic distance kinds
MANHATTAN, CHEBYSHEV, OCTILE = 0, 1, 2

SQRT2 = np.sqrt(2.0)

# Children per heap node. The open list stays small (about the search front), so a wide heap
# (fewer levels, children side by side in memory) measured faster than a binary one.
ARITY = 8


@njit(cache=True, nogil=True, inline="always")
def _place(heap_node, heap_key, pos, slot, node, key):
    heap_node[slot] = node
    heap_key[slot] = key
    pos[node] = slot


@njit(cache=True, nogil=True, inline="always")
def _sift_up(heap_node, heap_key, pos, slot, node, key):
    """Place ``node`` with ``key`` at ``slot`` or above (insert, or decrease-key)."""
    while slot > 0:
        parent = (slot - 1) // ARITY
        parent_key = heap_key[parent]
        if parent_key <= key:
            break
        _place(heap_node, heap_key, pos, slot, heap_node[parent], parent_key)
        slot = parent
    _place(heap_node, heap_key, pos, slot, node, key)


@njit(cache=True, nogil=True, inline="always")
def _pop(heap_node, heap_key, pos, size):
    """Remove the minimum; returns it and the new size. The caller marks it CLOSED."""
    top = heap_node[0]
    size -= 1
    if size > 0:
        node = heap_node[size]
        key = heap_key[size]
        slot = 0
        while True:
            first = ARITY * slot + 1
            if first >= size:
                break
            best = first
            best_key = heap_key[first]
            for child in range(first + 1, min(first + ARITY, size)):
                if heap_key[child] < best_key:
                    best_key = heap_key[child]
                    best = child
            if key <= best_key:
                break
            _place(heap_node, heap_key, pos, slot, heap_node[best], best_key)
            slot = best
        _place(heap_node, heap_key, pos, slot, node, key)
    return top, size


@njit(cache=True, nogil=True, inline="always")
def _heuristic(dr, dc, kind, scale):
    """``scale`` × the distance of a cell ``dr`` rows and ``dc`` columns from the goal."""
    if kind == MANHATTAN:
        return scale * (dr + dc)
    lo = min(dr, dc)
    hi = max(dr, dc)
    if kind == CHEBYSHEV:
        return scale * hi
    return scale * (hi + (SQRT2 - 1.0) * lo)


@njit(cache=True, nogil=True)
def best_first(cost, width, start, goal, connectivity, corner_cutting, geometric, h_kind, h_scale,
               dist, step_in, pos, heap_node, heap_key, state, budget, oriented, start_term):
    """Expand up to ``budget`` nodes of Dijkstra/A* from ``start`` towards ``goal``.

    ``cost`` float64 or float32 flat padded grid (inf blocked; sums are float64 either way);
    ``oriented``: 8 entries per cell, a step in direction k reading entry k of its cells
    (``c_k``), else one (``c``). ``geometric``: step cost is length·(c_k[u] + c_k[v])/2
    (cost_distance), else c_k[v] (cell_sum); ``start_term`` adds c_k[start] to the steps out
    of the start (oriented cell_sum: the start cell costs the bin of the first move). ``h_scale`` 0 gives
    Dijkstra. ``step_in[v]`` (int8) records the neighbour offset by which v was last
    improved, for :func:`trace`. The caller fills ``dist`` with inf and sets ``dist[start]`` (c[start] for
    cell_sum, 0 for cost_distance); ``pos`` needs no initial value: it is read only where
    ``dist < inf``. On the first call ``state`` is zero and start is pushed; ``state`` is
    updated in place.
    """
    goal_row = goal // width
    goal_col = goal - goal_row * width
    size = state[HEAP_SIZE]
    expanded = state[EXPANDED]
    if size == 0 and expanded == 0:
        start_row = start // width
        _sift_up(heap_node, heap_key, pos, 0, start,
                 dist[start] + _heuristic(abs(start_row - goal_row),
                                          abs(start - start_row * width - goal_col), h_kind, h_scale))
        size = 1
    # neighbour offsets: 4 axial first, then 4 diagonal with the two axial offsets they pass
    offsets = _offsets(width)
    side_a = np.array([0, 0, 0, 0, -width, -width, width, width])
    side_b = np.array([0, 0, 0, 0, -1, 1, -1, 1])
    d_row = np.array([-1, 1, 0, 0, -1, -1, 1, 1])
    d_col = np.array([0, 0, -1, 1, -1, 1, -1, 1])
    n_offsets = 8 if connectivity == 8 else 4
    stride = 8 if oriented else 1
    status = RUNNING
    done = 0
    while done < budget:
        if size == 0:
            status = EXHAUSTED
            break
        u, size = _pop(heap_node, heap_key, pos, size)
        pos[u] = CLOSED
        expanded += 1
        done += 1
        if u == goal:
            status = FOUND
            break
        g = dist[u]
        cu = np.float64(cost[u])  # float32 costmaps: all arithmetic in float64
        u_row = u // width
        u_col = u - u_row * width
        leaving_start = start_term and u == start
        for k in range(n_offsets):
            v = u + offsets[k]
            if oriented:
                cu = np.float64(cost[u * 8 + k])
                cv = np.float64(cost[v * 8 + k])
            else:
                cv = np.float64(cost[v])
            if k >= 4:
                if not corner_cutting and (np.isinf(cost[(u + side_a[k]) * stride + (k if oriented else 0)])
                                           or np.isinf(cost[(u + side_b[k]) * stride + (k if oriented else 0)])):
                    continue
                step = SQRT2 * 0.5 * (cu + cv) if geometric else cv
            else:
                step = 0.5 * (cu + cv) if geometric else cv
            if leaving_start:
                step += cu
            new_g = g + step
            # A blocked v gives new_g = inf; a closed v already holds its optimum, so the test
            # fails for both without reading pos[] (the common case costs one compare).
            old_g = dist[v]
            if new_g < old_g:
                unseen = old_g == np.inf
                if not unseen and pos[v] == CLOSED:
                    continue  # a rounding-level "improvement" of a closed node under A*
                dist[v] = new_g
                step_in[v] = k
                key = new_g
                if h_scale > 0.0:
                    key += _heuristic(abs(u_row + d_row[k] - goal_row),
                                      abs(u_col + d_col[k] - goal_col), h_kind, h_scale)
                if unseen:
                    _sift_up(heap_node, heap_key, pos, size, v, key)
                    size += 1
                else:
                    _sift_up(heap_node, heap_key, pos, pos[v], v, key)
    state[HEAP_SIZE] = size
    state[EXPANDED] = expanded
    state[STATUS] = status


@njit(cache=True, nogil=True)
def _offsets(width):
    """Flat-index steps: 4 axial (up, down, left, right), then 4 diagonal."""
    return np.array([-width, width, -1, 1, -width - 1, -width + 1, width - 1, width + 1])


@njit(cache=True, nogil=True)
def trace(step_in, width, start, goal):
    """Flat indices from ``start`` to ``goal``, walking back from goal against ``step_in``
    (the neighbour offset k by which the search last reached each cell)."""
    offsets = _offsets(width)
    count = 1
    node = goal
    while node != start:
        node -= offsets[step_in[node]]
        count += 1
    out = np.empty(count, dtype=np.int64)
    node = goal
    for i in range(count - 1, -1, -1):
        out[i] = node
        if i:
            node -= offsets[step_in[node]]
    return out
