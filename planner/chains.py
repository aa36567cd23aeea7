"""Paths out of the search kernel's labels (:mod:`planner.search`): flat cells along the move
codes of a forward search back to its start, or of a backward search (a cost-to-go field)
on to its goal, and flat cells as (row, col)."""

from __future__ import annotations

import numpy as np
from numba import njit

from planner.search_rules import CODE, FROM_START, moves


@njit(cache=True, nogil=True)
def after_start(start, after):
    """``start`` then the flat cells ``after``."""
    path = np.empty(after.size + 1, dtype=np.int64)
    path[0] = start
    path[1:] = after
    return path


@njit(cache=True, nogil=True)
def cells_of(flat, width):
    """``[K, 2]`` int64 (row, col) of flat cell indices."""
    out = np.empty((flat.size, 2), dtype=np.int64)
    for i in range(flat.size):
        out[i, 0] = flat[i] // width
        out[i, 1] = flat[i] - out[i, 0] * width
    return out


@njit(cache=True, nogil=True)
def chain_to(codes, width, cell, start, virtual_start):
    """Flat cells from the start of a forward search to ``cell``, following the move codes back
    (to the start cell; with a virtual start, to the first code ``FROM_START + k``: the start
    cell may come again later)."""
    move_dr, move_dc, _ = moves()
    count = 1
    node = cell
    while virtual_start or node != start:
        k = codes[node] & CODE
        count += 1
        if k >= FROM_START:
            break
        node -= move_dr[k] * width + move_dc[k]
    out = np.empty(count, dtype=np.int64)
    node = cell
    for i in range(count - 1, -1, -1):
        out[i] = node
        if i:
            k = codes[node] & CODE
            node = start if k >= FROM_START else node - (move_dr[k] * width + move_dc[k])
    return out


@njit(cache=True, nogil=True)
def chain_from(codes, width, cell, goal):
    """Flat cells from ``cell`` to the goal of a backward search, along the move codes (the
    side's own part of a state's records, or a field's codes)."""
    move_dr, move_dc, _ = moves()
    count = 1
    node = cell
    while node != goal:
        k = codes[node] & CODE
        node += move_dr[k] * width + move_dc[k]
        count += 1
    out = np.empty(count, dtype=np.int64)
    node = cell
    for i in range(count):
        out[i] = node
        if i < count - 1:
            k = codes[node] & CODE
            node += move_dr[k] * width + move_dc[k]
    return out


@njit(cache=True, nogil=True)
def met_path(rec, n, width, cell, from_start, start, goal, virtual_start):
    """Flat cells of the path a bidirectional search met at ``cell`` (``rec``: both sides' records,
    side 1 from ``n``): the forward chain to it and the backward chain from it, or, with
    ``from_start``, the virtual start's move into it and then the backward chain."""
    if from_start:
        before = np.array([start])
    else:
        before = chain_to(rec[:n], width, cell, start, virtual_start)[:-1]
    after = chain_from(rec[n:], width, cell, goal)
    path = np.empty(before.size + after.size, dtype=np.int64)
    path[:before.size] = before
    path[before.size:] = after
    return path
