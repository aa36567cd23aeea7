"""The continuous cost metric: exact traversal of straight segments through the grid.

Coordinates are (row, col) cell coordinates: cell (r, c) is the closed square
[r - 0.5, r + 0.5] × [c - 0.5, c + 0.5], its centre the point (r, c). The costmap is the
piecewise-constant field that takes cell (r, c)'s cost inside that square.

The cost of a segment is the integral of that field along it: the sum over the cells it
crosses of (length of the segment inside the cell) × (cell cost). A stretch that runs exactly
along a shared cell edge takes the mean of the two cells' costs. Between two cell centres this
is exactly the grid's ``cost_distance`` step (1 or √2 × the mean of the two costs), so a grid
path and a continuous polyline are measured alike.

A segment is *free* when it does not touch any blocked cell, the touching including edges and
corners (it may not pass through the corner point between two blocked diagonal cells, nor run
along a blocked cell's edge, nor end on one) — on grid steps this is ``corner_cutting=False``.
The inf border of the padded grid (:mod:`planner.grid`) blocks everything off the map. A
segment that is not free costs ``inf``.

**Oriented costmaps** (``layers`` ``[K, H + 2, W + 2]``, :meth:`planner.grid.Grid.padded_layers`):
a segment runs in one heading, ``atan2(d_row, d_col)``, and is integrated over the layer of its
heading bin (:mod:`planner.headings`' rule: the nearest bin centre, the mean of the two bins at
a tie; blocked when either is). A segment between two neighbouring cell centres then costs what
the grid ``cost_distance`` move costs. An unoriented costmap is the case K = 1.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from planner.headings import TIE_TOLERANCE

# Parameter tolerance for "the segment passes exactly through a grid vertex / along an edge":
# within it the segment is taken to touch both neighbouring cells (the conservative reading).
TOUCH_EPS = 1e-9


@njit(cache=True, nogil=True)
def _first_cell(p, d):
    """Index of the cell a segment starting at shifted coordinate ``p`` (cell k spans
    [k, k + 1]) enters when moving with sign ``d``; and whether ``p`` lies on a grid line."""
    on_line = abs(p - round(p)) <= TOUCH_EPS
    if on_line:
        k = int(round(p))
        return (k if d >= 0 else k - 1), on_line
    return int(math.floor(p)), on_line


@njit(cache=True, nogil=True)
def point_free(cost, row, col):
    """True when no blocked cell's closed square contains the point (row, col)."""
    y, x = row + 1.5, col + 1.5  # padded index space: cell (r, c) spans [r+1, r+2]
    height, width = cost.shape
    iy, on_y = _first_cell(y, 1.0)
    ix, on_x = _first_cell(x, 1.0)
    for a in range(iy - 1 if on_y else iy, iy + 1):
        for b in range(ix - 1 if on_x else ix, ix + 1):
            if a < 0 or b < 0 or a >= height or b >= width or np.isinf(cost[a, b]):
                return False
    return True


@njit(cache=True, nogil=True)
def segment_cost(cost, r0, c0, r1, c1):
    """Integral of ``cost`` (2-D padded, inf blocked) along (r0, c0) → (r1, c1); inf if not free."""
    if not (point_free(cost, r0, c0) and point_free(cost, r1, c1)):
        return np.inf
    height, width = cost.shape
    y0, x0 = r0 + 1.5, c0 + 1.5
    dy, dx = r1 - r0, c1 - c0
    length = math.hypot(dy, dx)
    if length == 0.0:
        return 0.0
    iy, on_y = _first_cell(y0, dy)
    ix, on_x = _first_cell(x0, dx)
    # Along a grid line the stretch touches the cells on both sides: (iy, ix) is then the
    # one above / right of the line and (iy - 1, ix) / (iy, ix - 1) the other.
    along_y = on_y and abs(dy) <= TOUCH_EPS * length
    along_x = on_x and abs(dx) <= TOUCH_EPS * length
    if along_y:
        iy = int(round(y0))
    if along_x:
        ix = int(round(x0))
    sy = 1 if dy > 0 else -1
    sx = 1 if dx > 0 else -1
    t_max_y = ((iy + (1 if dy > 0 else 0)) - y0) / dy if not along_y and dy != 0.0 else np.inf
    t_max_x = ((ix + (1 if dx > 0 else 0)) - x0) / dx if not along_x and dx != 0.0 else np.inf
    t_delta_y = abs(1.0 / dy) if t_max_y != np.inf else np.inf
    t_delta_x = abs(1.0 / dx) if t_max_x != np.inf else np.inf
    total = 0.0
    t = 0.0
    while True:
        if iy < 0 or ix < 0 or iy >= height or ix >= width:
            return np.inf
        here = np.float64(cost[iy, ix])
        if along_y:
            here = 0.5 * (here + np.float64(cost[iy - 1, ix]))
        elif along_x:
            here = 0.5 * (here + np.float64(cost[iy, ix - 1]))
        if np.isinf(here):
            return np.inf
        t_next = min(t_max_y, t_max_x, 1.0)
        total += (t_next - t) * length * here
        if t_next >= 1.0:
            return total
        t = t_next
        if abs(t_max_y - t_max_x) <= TOUCH_EPS:
            # through a grid vertex: the two cells beside it are touched at the corner
            if np.isinf(cost[iy + sy, ix]) or np.isinf(cost[iy, ix + sx]):
                return np.inf
            iy += sy
            ix += sx
            t_max_y += t_delta_y
            t_max_x += t_delta_x
        elif t_max_y < t_max_x:
            iy += sy
            t_max_y += t_delta_y
        else:
            ix += sx
            t_max_x += t_delta_x


@njit(cache=True, nogil=True)
def polyline_cost(cost, points):
    """Sum of :func:`segment_cost` over consecutive ``points`` [K, 2] (row, col) on a 2-D padded
    ``cost``: :func:`oriented_polyline_cost` with its one bin."""
    return oriented_polyline_cost(cost.reshape((1, cost.shape[0], cost.shape[1])), points)


@njit(cache=True, nogil=True)
def segment_bins(d_row, d_col, headings):
    """The heading bin (twice) of the direction ``(d_row, d_col)`` among ``headings`` bins, or
    the two bins it lies exactly between: :func:`planner.headings.heading_bins`, compiled."""
    tau = 2.0 * math.pi
    position = (math.atan2(d_row, d_col) % tau) * headings / tau
    low = math.floor(position)
    if abs(position - low - 0.5) <= TIE_TOLERANCE:
        return int(low) % headings, int(low + 1) % headings
    nearest = int(round(position)) % headings
    return nearest, nearest


@njit(cache=True, nogil=True)
def oriented_segment_cost(layers, r0, c0, r1, c1):
    """Integral along (r0, c0) → (r1, c1) of the padded layer of the segment's heading bin
    (``layers`` [K, H + 2, W + 2]; the mean of two layers at a tie); inf if not free there."""
    a, b = segment_bins(r1 - r0, c1 - c0, layers.shape[0])
    total = segment_cost(layers[a], r0, c0, r1, c1)
    if b != a:
        total = 0.5 * (total + segment_cost(layers[b], r0, c0, r1, c1))
    return total


@njit(cache=True, nogil=True)
def oriented_polyline_cost(layers, points):
    """Sum of :func:`oriented_segment_cost` over consecutive ``points`` [K, 2] (row, col)."""
    total = 0.0
    for i in range(points.shape[0] - 1):
        total += oriented_segment_cost(layers, points[i, 0], points[i, 1], points[i + 1, 0], points[i + 1, 1])
    return total


def crossed_values(layers: np.ndarray, points: np.ndarray) -> np.ndarray:
    """float64 ``[N]``: for each cell of :func:`polyline_cells` (``points`` [M, 2], M >= 2), the
    value of ``layers`` (``[K, H, W]``, unpadded) there in the heading bin of the first segment
    that crosses it (:func:`binned_values`)."""
    cells, segment = polyline_crossings(points)
    return binned_values(layers, cells, np.diff(points, axis=0)[segment])


def binned_values(layers: np.ndarray, cells: np.ndarray, steps: np.ndarray) -> np.ndarray:
    """float64 ``[N]``: ``layers`` (``[K, H, W]``) at ``cells`` [N, 2], each in the heading bin of
    its direction ``steps`` [N, 2] (d_row, d_col) — the mean of two bins at a tie; K = 1 reads
    the one layer."""
    bins = np.array([segment_bins(float(d_row), float(d_col), layers.shape[0]) for d_row, d_col in steps],
                    dtype=np.int64).reshape(-1, 2)
    return 0.5 * (layers[bins[:, 0], cells[:, 0], cells[:, 1]].astype(np.float64)
                  + layers[bins[:, 1], cells[:, 0], cells[:, 1]].astype(np.float64))


@njit(cache=True, nogil=True)
def polyline_cells(points):
    """The (row, col) cells a polyline crosses with positive length, in order, [K, 2] int64.

    (Cells touched only at a corner or along an edge are not listed.)"""
    return polyline_crossings(points)[0]


@njit(cache=True, nogil=True)
def polyline_crossings(points):
    """:func:`polyline_cells` and, for each, the index of the first segment crossing it [K] int64
    (a one-point or zero-length polyline: its point's cell, segment 0)."""
    out = []
    segment = []
    for i in range(points.shape[0] - 1):
        r0, c0, r1, c1 = points[i, 0], points[i, 1], points[i + 1, 0], points[i + 1, 1]
        length = math.hypot(r1 - r0, c1 - c0)
        if length == 0.0:
            continue
        # sample each stretch between consecutive grid-line crossings at its midpoint
        ts = [0.0, 1.0]
        for a, b in ((r0, r1), (c0, c1)):
            lo, hi = min(a, b), max(a, b)
            k = math.floor(lo + 0.5) + 0.5
            while k < hi:
                if k > lo:
                    ts.append((k - a) / (b - a))
                k += 1.0
        ts.sort()
        for j in range(len(ts) - 1):
            if ts[j + 1] - ts[j] <= 1e-12:
                continue
            tm = 0.5 * (ts[j] + ts[j + 1])
            row = int(math.floor(r0 + tm * (r1 - r0) + 0.5))
            col = int(math.floor(c0 + tm * (c1 - c0) + 0.5))
            if not out or out[-1][0] != row or out[-1][1] != col:
                out.append((row, col))
                segment.append(i)
    if not out and points.shape[0] > 0:
        out.append((int(math.floor(points[0, 0] + 0.5)), int(math.floor(points[0, 1] + 0.5))))
        segment.append(0)
    result = np.empty((len(out), 2), dtype=np.int64)
    first = np.empty(len(out), dtype=np.int64)
    for i in range(len(out)):
        result[i, 0] = out[i][0]
        result[i, 1] = out[i][1]
        first[i] = segment[i]
    return result, first
