"""The compiled kernels' own array accesses under numba's bounds checks: the relaxed atomic loads
and stores of the two-thread search (LLVM intrinsics, not numba's indexing) are checked like a
plain ``array[index]`` where numba checks bounds (``NUMBA_BOUNDSCHECK=1``, or ``boundscheck=True``
on the function), so a bounds-checked run of the planner covers them too."""

from __future__ import annotations

import numpy as np
import pytest
from numba import njit

from planner.search_rules import relaxed_load, relaxed_store
from planner.traversal import segment_cost


@njit(boundscheck=True)
def _checked_load(array, index):
    return relaxed_load(array, index)


@njit(boundscheck=True)
def _checked_store(array, index, value):
    relaxed_store(array, index, value)


@njit
def _unchecked_load(array, index):
    return relaxed_load(array, index)


def test_relaxed_loads_and_stores_read_and_write_the_item():
    values = np.arange(6, dtype=np.int64)  # (each compiled signature costs a second of the fast tier)
    _checked_store(values, 4, 9)
    assert values.tolist() == [0, 1, 2, 3, 9, 5]
    assert _checked_load(values, 4) == 9 and _unchecked_load(values, 5) == 5
    strided = np.arange(12, dtype=np.int64)[::3]  # not contiguous: the item's address follows the stride
    assert _checked_load(strided, 2) == 6


@pytest.mark.parametrize("index", [-1, 6, 1 << 40])
def test_relaxed_loads_and_stores_out_of_bounds_raise_where_bounds_are_checked(index):
    values = np.arange(6, dtype=np.int64)
    with pytest.raises(IndexError):
        _checked_load(values, index)
    with pytest.raises(IndexError):
        _checked_store(values, index, 1)
    assert values.tolist() == list(range(6))


def _sampled_integral(padded: np.ndarray, start: np.ndarray, end: np.ndarray, samples: int) -> tuple[float, bool]:
    """The integral of the padded costs along start → end by the midpoint rule (a sample on a
    cell edge reads the mean of the cells beside it), and whether some sample lies inside a
    blocked cell or off the map (cell (r, c) is [r − ½, r + ½]²)."""
    t = (np.arange(samples) + 0.5) / samples
    points = start + t[:, None] * (end - start)
    upper = np.floor(points + 0.5).astype(np.int64) + 1           # padded index of the cell at or above
    on_edge = np.abs(points + 0.5 - np.round(points + 0.5)) < 1e-12
    values = np.zeros(samples)
    for lower_row in (False, True):
        for lower_col in (False, True):
            cells = upper - np.array([lower_row, lower_col]) * on_edge
            inside = ((cells >= 0) & (cells < np.array(padded.shape))).all(axis=1)
            read = np.full(samples, np.inf)
            read[inside] = padded[cells[inside, 0], cells[inside, 1]]
            values += read / 4
    length = float(np.hypot(*(end - start)))
    blocked = bool(np.isinf(values).any())
    return (np.inf if blocked else float(np.mean(values)) * length), blocked


def test_segment_costs_anywhere_on_and_off_random_maps_are_in_bounds_and_integrals():
    # segments from and to random points, cell centres, edges and corners, on the map and off it
    # (through the inf border): each is inf where a sample lies in a blocked cell, else the
    # integral (a segment only touching a blocked cell may be inf as well: not free)
    rng = np.random.default_rng(5)
    checked = 0
    for _ in range(200):
        height, width = (int(v) for v in rng.integers(1, 9, 2))
        padded = np.full((height + 2, width + 2), np.inf)
        padded[1:-1, 1:-1] = rng.uniform(1.0, 5.0, (height, width))
        padded[1:-1, 1:-1][rng.random((height, width)) < 0.15] = np.inf
        ends = []
        for _ in range(2):
            off = rng.random() < 0.2  # on the map, or anywhere up to a cell beyond it
            point = rng.uniform(-1.5 if off else -0.45, np.array([height, width]) + (0.5 if off else -0.55))
            kind = rng.integers(0, 3)  # anywhere, a cell centre, a cell edge or corner
            ends.append(point if kind == 0 else np.round(point) + (0.5 if kind == 2 else 0.0))
        start, end = ends
        found = segment_cost(padded, start[0], start[1], end[0], end[1])
        reference, blocked = _sampled_integral(padded, start, end, 4000)
        if blocked:
            assert found == np.inf
        elif np.isfinite(found):
            assert found == pytest.approx(reference, rel=2e-3, abs=2e-3)
            checked += 1
    assert checked > 30
