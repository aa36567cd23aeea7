"""Opening a search of the compiled kernel (:mod:`planner.search`): the seeds of a side's open
list, keyed with the bidirectional potential :func:`potential` (the kernel's keys), or with
landmarks :func:`landmark_potential` (:mod:`planner.landmarks`)."""

from __future__ import annotations

import numpy as np
from numba import njit

from planner.buckets import put
from planner.heap import push
from planner.search_rules import (FROM_START, GEN_SHIFT, BLOCK_SHIFT, LOW, SIZE, SLOTS, distance, entry, first_move,
                                  moves, record)


@njit(cache=True, nogil=True, inline="always")
def potential(row, col, tr, tc, orow, ocol, kind, h_scale, wt, wo):
    """A cell's potential, ``wt·h(cell, target) − wo·h(cell, origin)`` with ``h`` = ``h_scale`` ×
    the heuristic distance of kind ``kind``: added to ``g``, the cell's key."""
    key = 0.0
    if wt != 0.0:
        key += wt * h_scale * distance(abs(row - tr), abs(col - tc), kind)
    if wo != 0.0:
        key -= wo * h_scale * distance(abs(row - orow), abs(col - ocol), kind)
    return key


@njit(cache=True, nogil=True, inline="always")
def landmark_potential(marks, aims, aim_side, v, half_v, row, col, tr, tc, orow, ocol, kind, h_scale, wt, wo):
    """:func:`potential` with each side's heuristic the larger of ``h_scale`` × the distance and
    the landmarks' bound (:mod:`planner.landmarks`): ``marks`` [L·n] float32 (landmark l's values
    at offset l·n), ``aims`` [3, A + 1] for the A landmarks this search reads: their values at the
    target (row 0) and the start (row 1), each row followed by that cell's half cost, and their
    offsets in ``marks`` (row 2); ``aim_side`` the row of this side's aim (0
    forward, 1 backward); ``half_v`` cell v's half cost (cell_sum: c(v)/2, else 0). A landmark
    whose value at v or at the aim is inf (another component) bounds nothing. With ``wo`` 0 (a
    forward search: how landmark searches run) the origin's bound is not computed."""
    count = aims.shape[1] - 1
    other = 1 - aim_side
    sign = 1.0 - 2.0 * aim_side  # the half costs' sign: d(v, t) forward, d(s, v) backward
    both = wo != 0.0
    phi_aim = 0.0
    phi_from = 0.0
    for landmark in range(count):
        x = np.float64(marks[np.int64(aims[2, landmark]) + v])
        if x < np.inf:
            a = aims[aim_side, landmark]
            if a < np.inf:
                phi_aim = max(phi_aim, abs(a - x))
            if both:
                b = aims[other, landmark]
                if b < np.inf:
                    phi_from = max(phi_from, abs(b - x))
    h_aim = max(h_scale * distance(abs(row - tr), abs(col - tc), kind),
                phi_aim + sign * (aims[aim_side, count] - half_v))
    if not both:
        return wt * h_aim
    h_from = max(h_scale * distance(abs(row - orow), abs(col - ocol), kind),
                 phi_from - sign * (aims[other, count] - half_v))
    return wt * h_aim - wo * h_from


@njit(cache=True, nogil=True)
def _enter(hnode, hkey, heap, heads, info, side, size, node, key, delta):
    """Put a seed on a side's open list (``size`` entries; ``heap`` its offset): the heap, or
    with ``delta`` > 0 its bucket (:mod:`planner.buckets`); returns the new size."""
    if delta == 0.0:
        return push(hnode, hkey, heap, size, node, key)
    ring = heads.size // 2
    index = max(np.int64(key / delta), 0)
    if size == 0 or index < info[side, LOW]:
        info[side, LOW] = index
    free, used = put(hnode, heads, side * ring + (index & (ring - 1)), info[0, SLOTS], info[1, SLOTS], node)
    info[0, SLOTS] = free
    info[1, SLOTS] = used
    return size + 1


@njit(cache=True, nogil=True)
def seed(rules, forward, side, start, goal, start_term, virtual_start, gen, rec, blocks, hnode, hkey, heads, info,
         kind, h_scale, wt, wo, delta, marks, aims):
    """Open one side (0 or 1; ``rec`` holds one record per cell per side): forward at the start
    (labelled ``start_term``; with a virtual start — oriented cell_sum — every first move k
    instead, the cell v it enters labelled ``c_k[s] + c_k[v]`` with code ``FROM_START + k``, s
    itself unlabelled), or backward at the
    goal (cost to go 0). Keys as in the module docstring; the open list (heap, or buckets of
    width ``delta`` > 0) has room for 8 entries. ``marks`` / ``aims``: landmarks (unoriented
    only; ``marks`` empty: none), as :func:`landmark_potential` reads them."""
    cost, stride, height, width, n_moves, corner_cutting, geometric, unknown, lethal = rules
    move_dr, move_dc, _ = moves()
    n = height * width
    base = side * n
    heap = side * (hnode.size // 2)
    tag = gen << GEN_SHIFT
    sr = start // width
    sc = start - sr * width
    tr = goal // width
    tc = goal - tr * width
    if not forward or not virtual_start:
        origin, label = (start, start_term) if forward else (goal, 0.0)
        orow, ocol = (sr, sc) if forward else (tr, tc)
        if marks.size > 0:
            half = 0.0 if geometric else 0.5 * entry(cost[origin], unknown, lethal)
            key = label + landmark_potential(marks, aims, 0 if forward else 1, origin, half, orow, ocol,
                                             tr if forward else sr, tc if forward else sc, orow, ocol, kind,
                                             h_scale, wt, wo)
        else:
            key = label + potential(orow, ocol, tr if forward else sr, tc if forward else sc,
                                     orow, ocol, kind, h_scale, wt, wo)
        rec[base + origin] = record(label, tag)
        blocks[(base + origin) >> BLOCK_SHIFT] = gen
        info[side, SIZE] = _enter(hnode, hkey, heap, heads, info, side, 0, origin, key, delta)
        return
    size = 0
    for k in range(n_moves):
        nr = sr + move_dr[k]
        nc = sc + move_dc[k]
        if nr < 0 or nr >= height or nc < 0 or nc >= width:
            continue
        v = nr * width + nc
        new_g = first_move(cost, stride, width, corner_cutting, unknown, lethal, move_dr, move_dc, start, k)
        if not new_g < np.inf:
            continue
        rec[base + v] = record(new_g, tag | (FROM_START + k))
        blocks[(base + v) >> BLOCK_SHIFT] = gen
        size = _enter(hnode, hkey, heap, heads, info, side, size, v,
                      new_g + potential(nr, nc, tr, tc, sr, sc, kind, h_scale, wt, wo), delta)
    info[side, SIZE] = size
