"""Answers read from a goal's cost-to-go field (a backward search of :mod:`planner.search`):
a start's path down a complete field, or a watched start's answer from a field still being
computed."""

from __future__ import annotations

import numpy as np
from numba import njit

from planner.chains import after_start, cells_of, chain_from
from planner.search_rules import EXHAUSTED, FOUND, RUNNING, STATUS, closed_at, first_move, label_of, moves


@njit(cache=True, nogil=True)
def walk(cost, stride, height, width, n_moves, corner_cutting, unknown, lethal, costs, codes, start, goal,
         start_term, virtual_start, best):
    """The path from ``start`` down a complete cost-to-go field (``costs`` to go, inf where
    unreachable, and ``codes``: each cell's first move); ``best[0]`` its cost (inf: no path).
    With a virtual start, the best first move k (``c_k[s] + c_k[v]`` + v's cost to go)."""
    move_dr, move_dc, _ = moves()
    if not virtual_start:
        if not costs[start] < np.inf:
            return cells_of(np.empty(0, dtype=np.int64), width)
        best[0] = start_term + costs[start]
        return cells_of(chain_from(codes, width, start, goal), width)
    sr = start // width
    sc = start - sr * width
    for k in range(n_moves):
        if not (0 <= sr + move_dr[k] < height and 0 <= sc + move_dc[k] < width):
            continue
        v = start + move_dr[k] * width + move_dc[k]
        through = costs[v] + first_move(cost, stride, width, corner_cutting, unknown, lethal, move_dr, move_dc,
                                        start, k)
        if through < best[0]:
            best[0] = through
            best[1] = v
    if not best[0] < np.inf:
        return cells_of(np.empty(0, dtype=np.int64), width)
    return cells_of(after_start(start, chain_from(codes, width, np.int64(best[1]), goal)), width)


@njit(cache=True, nogil=True)
def field_answer(rec, info, gen, width, start, goal, start_term, virtual_start, best):
    """A watched start's answer from a backward search (a cost-to-go field) that has STOPPED or
    run dry: FOUND with ``best[0]`` its cost and the path returned, or EXHAUSTED (no path); a
    field still RUNNING (out of budget) answers nothing yet."""
    empty = cells_of(np.empty(0, dtype=np.int64), width)
    if info[0, STATUS] == RUNNING or start < 0:  # still running, or no start watched
        return empty
    if virtual_start:
        if not best[0] < np.inf:
            info[0, STATUS] = EXHAUSTED
            return empty
        info[0, STATUS] = FOUND
        return cells_of(after_start(start, chain_from(rec, width, np.int64(best[1]), goal)), width)
    if not closed_at(rec, start, gen):
        info[0, STATUS] = EXHAUSTED
        return empty
    best[0] = start_term + label_of(rec[start])
    info[0, STATUS] = FOUND
    return cells_of(chain_from(rec, width, start, goal), width)
