"""Heading-aware windows: the map resampled on a grid rotated to a heading.

A robot-frame model sees its window in the robot's frame: the map is resampled on a grid of
the map's resolution rotated to the robot's heading, and the corner features
(``costmodel.model.features``) are computed on that grid, so ``elevation.dx`` is the slope *along*
the heading (uphill ahead > 0) and ``elevation.dy`` the slope *across* it (rising to the left
> 0). Everything below is exact and shared by training samples, per-window scoring
(``CostModel.score_cells`` with a yaw) and oriented costmaps, so all three see identical
windows.

**Headings.** Radians, counter-clockwise from +x (the map's columns). Bin ``k`` of ``K`` is
centred on ``2πk/K`` (:func:`bin_heading`). A heading's direction is ``(cos θ, sin θ)`` with
components of magnitude below 1e-12 taken as 0, so that at multiples of π/2 the rotated grid
is exactly the map's grid, permuted.

**The rotated grid of heading θ.** Continuous map-cell coordinates put cell ``(r, c)``'s
centre at ``(row, col) = (r, c)``. Lattice point ``(p, q)`` of the rotated grid lies at

    col = c* + (q·cos θ − p·sin θ),    row = r* + (q·sin θ + p·cos θ)

— rotated columns ``q`` run along the heading, rotated rows ``p`` to its left. The pivot
``(r*, c*)`` is the map cell that contains the frame's origin (0, 0), possibly off the map
(``TerrainMap.world_to_cell(0, 0)``): the rotated grid is fixed in the world, so maps that share
a cell lattice (crops of one map) give identical windows. At θ = 0 the lattice point
``(p, q)`` is map cell ``(r* + p, c* + q)``.

**Interpolation (bilinear, one rule).** A lattice point at ``(row, col)`` takes, in each layer,
the bilinear interpolation of the (up to) four map cells around it: with ``r0 = floor(row)``,
``t = row − r0`` (and ``c0``, ``u`` for columns) the weights are ``(1−t)(1−u)``, ``(1−t)u``,
``t(1−u)``, ``tu`` on cells ``(r0, c0)``, ``(r0, c0+1)``, ``(r0+1, c0)``, ``(r0+1, c0+1)``; only
cells with a positive weight take part (a point on a cell centre is that cell, exactly). It is
**unknown** (NaN) in a layer when any cell that takes part is unknown (NaN or infinite) in
that layer, and **off the map** when any cell that takes part lies off the map (then NaN in
every layer). Sums are taken in float64, in the order above, and stored as float32. Bilinear
interpolation is exact on planes: a map ``z = a·x + b·y`` gives ``elevation.dx = a cos θ +
b sin θ`` and ``elevation.dy = −a sin θ + b cos θ`` at every heading.

**The window of cell (r, c) at heading θ.** Its centre is the lattice point nearest the cell's
centre: ``q = floor(q̂ + 1/2)``, ``p = floor(p̂ + 1/2)`` with ``q̂ = dc·cos θ + dr·sin θ``,
``p̂ = dr·cos θ − dc·sin θ``, ``(dr, dc) = (r − r*, c − c*)`` (ties go to the larger index).
It covers rotated rows ``p − w//2 … p − w//2 + w − 1`` and columns
``q + a − w//2 … q + a − w//2 + w − 1``: the map-frame centre convention
(``costmodel.model.samples``) on the rotated grid, shifted ``a`` cells ahead along the heading (the
card's ``window_ahead``, default 0). It is scored when none of its ``w²`` lattice points is off
the map and at most ``max_unknown_cells`` of them are unknown (in any of the model's
layers); otherwise the cell's cost for that heading is NaN. Unknown points inside an accepted
window are filled at the feature level exactly as on the map grid.

**Oriented costmaps** (:func:`heading_costmap`): for each heading the map is resampled once
onto the rotated grid (in bands of window centres, so memory stays bounded and only the
rotated region that holds the map's window centres is scored), the dense scorer
(``costmodel.model.dense``) runs on it, and each map cell takes the output of its window centre.
This equals scoring each window alone (tested to 1e-4 relative).
"""

from __future__ import annotations

import math
from collections.abc import Iterable, Iterator, Sequence

import numpy as np
from numba import njit

from costmodel.core.errors import ModelError
from costmodel.core.terrain_map import TerrainMap

DEFAULT_HEADINGS = 16        # K of a robot-frame model's oriented costmaps
MAX_HEADINGS = 360
AXIS_EPSILON = 1e-12         # |cos θ|, |sin θ| below this are 0: quarter turns are exact


def heading_count(headings: int | None, default: int) -> int:
    """K asked of a costmap call: ``default`` (the model's) for None, else an integer in
    1..:data:`MAX_HEADINGS` — a clear error for anything else (a bool, a float, out of range)."""
    if headings is None:
        return default
    if isinstance(headings, bool) or not isinstance(headings, (int, np.integer)) or not 1 <= headings <= MAX_HEADINGS:
        raise ModelError(f"headings must be an integer in 1..{MAX_HEADINGS}, got {headings!r}")
    return int(headings)


def bin_heading(k: int, count: int) -> float:
    """Heading in radians at the centre of bin ``k`` of ``count``: ``2πk/count``."""
    return 2.0 * math.pi * k / count


def direction(heading: float) -> tuple[float, float]:
    """``(cos θ, sin θ)`` with components below :data:`AXIS_EPSILON` in magnitude set to 0
    (computed by the kernels' own rule, so every path uses the same bits)."""
    return _direction(np.float64(heading))


def pivot(terrain: TerrainMap) -> tuple[int, int]:
    """``(r*, c*)``: the map cell (maybe off the map) holding the frame's origin (0, 0)."""
    rows, cols = terrain.world_to_cell(0.0, 0.0)
    return int(rows), int(cols)


# --- kernels ---------------------------------------------------------------------------------
# One direction rule and one point rule for every path: identical arithmetic, so identical windows.

@njit(cache=True, nogil=True)
def _direction(heading):
    c = math.cos(heading)
    s = math.sin(heading)
    return (0.0 if abs(c) < AXIS_EPSILON else c), (0.0 if abs(s) < AXIS_EPSILON else s)


@njit(cache=True, nogil=True, inline="always")
def _lattice_point(p, q, pivot_row, pivot_col, c, s):
    """Continuous map-cell ``(row, col)`` of rotated lattice point ``(p, q)``."""
    return pivot_row + (q * s + p * c), pivot_col + (q * c - p * s)


@njit(cache=True, nogil=True)
def nearest_centre(r, col, pivot_row, pivot_col, c, s):
    """Rotated lattice point ``(p, q)`` nearest the centre of map cell ``(r, col)``."""
    dr = np.float64(r - pivot_row)
    dc = np.float64(col - pivot_col)
    return math.floor(dr * c - dc * s + 0.5), math.floor(dc * c + dr * s + 0.5)


@njit(cache=True, nogil=True, inline="always")
def _sample(cells, row, col, values, n):
    """Bilinear value of every layer at ``(row, col)`` into ``values[:, n]``; True when off the map.

    A weight-0 neighbour is clamped onto the cell it pairs with (``r1 = r0`` when ``t = 0``),
    which takes part with a positive weight: so the four-term sum needs no branch, a NaN or
    infinite cell that takes part makes it non-finite, one that does not never enters it, and
    adding ``0·z`` leaves the sum's value as it is."""
    height, width = cells.shape[1], cells.shape[2]
    r0 = math.floor(row)
    c0 = math.floor(col)
    t = row - r0
    u = col - c0
    r1 = r0 + 1 if t > 0.0 else r0
    c1 = c0 + 1 if u > 0.0 else c0
    off = r0 < 0 or c0 < 0 or r1 > height - 1 or c1 > width - 1
    if off:                    # read a cell that exists; the value is discarded (no early return:
        r0 = r1 = c0 = c1 = 0  # measured 3x slower, it keeps LLVM from optimising the loop)
    w00, w01, w10, w11 = (1.0 - t) * (1.0 - u), (1.0 - t) * u, t * (1.0 - u), t * u
    for channel in range(cells.shape[0]):
        total = (w00 * np.float64(cells[channel, r0, c0]) + w01 * np.float64(cells[channel, r0, c1])
                 + w10 * np.float64(cells[channel, r1, c0]) + w11 * np.float64(cells[channel, r1, c1]))
        values[channel, n] = total if math.isfinite(total) and not off else np.nan
    return off


@njit(cache=True, nogil=True)
def sample_block(cells, pivot_row, pivot_col, heading, p0, q0, rows, cols):
    """The ``rows × cols`` lattice points from ``(p0, q0)`` on: values ``[C, rows·cols]``
    float32 and off-map flags ``[rows·cols]``."""
    c, s = _direction(heading)
    values = np.empty((cells.shape[0], rows * cols), dtype=np.float32)
    outside = np.empty(rows * cols, dtype=np.bool_)
    for i in range(rows):
        for j in range(cols):
            n = i * cols + j
            row, col = _lattice_point(np.float64(p0 + i), np.float64(q0 + j), pivot_row, pivot_col, c, s)
            outside[n] = _sample(cells, row, col, values, n)
    return values, outside


@njit(cache=True, nogil=True)
def _sample_windows(cells, pivot_row, pivot_col, headings, rows, cols, window, ahead):
    """Windows of cells ``(rows[n], cols[n])`` at ``headings[n]``: values
    ``[C, N·w·w]`` float32 and off-map flags ``[N·w·w]`` (point ``(n, a, b)`` at
    ``n·w² + a·w + b``, ``a`` the window row)."""
    count = rows.shape[0]
    size = window * window
    values = np.empty((cells.shape[0], count * size), dtype=np.float32)
    outside = np.empty(count * size, dtype=np.bool_)
    half = window // 2
    for n in range(count):
        c, s = _direction(headings[n])
        p, q = nearest_centre(rows[n], cols[n], pivot_row, pivot_col, c, s)
        for a in range(window):
            for b in range(window):
                m = n * size + a * window + b
                row, col = _lattice_point(np.float64(p - half + a), np.float64(q + ahead - half + b),
                                          pivot_row, pivot_col, c, s)
                outside[m] = _sample(cells, row, col, values, m)
    return values, outside


@njit(cache=True, nogil=True)
def window_centres(height, width, pivot_row, pivot_col, heading, p_lo, q_lo, centre_rows, centre_cols):
    """For every map cell the flat index ``i·centre_cols + j`` of its window centre
    ``(p_lo + i, q_lo + j)``, and per centre row ``i`` the least and largest ``j`` used."""
    c, s = _direction(heading)
    index = np.empty((height, width), dtype=np.int64)
    low = np.full(centre_rows, centre_cols, dtype=np.int64)
    high = np.full(centre_rows, -1, dtype=np.int64)
    for r in range(height):
        for col in range(width):
            p, q = nearest_centre(r, col, pivot_row, pivot_col, c, s)
            i, j = p - p_lo, q - q_lo
            index[r, col] = i * centre_cols + j
            low[i] = min(low[i], j)
            high[i] = max(high[i], j)
    return index, low, high


@njit(cache=True, nogil=True)
def gather(values, index):
    """``values[index]`` for a flat ``values`` and an ``[H, W]`` index (float32)."""
    out = np.empty(index.shape, dtype=np.float32)
    for r in range(index.shape[0]):
        for col in range(index.shape[1]):
            out[r, col] = values[index[r, col]]
    return out


# --- windows (training samples and the reference) --------------------------------------------

def heading_windows(cells: np.ndarray, terrain: TerrainMap, rows: np.ndarray, cols: np.ndarray,
                    headings: np.ndarray | float, window: int, ahead: int = 0) -> tuple[np.ndarray, np.ndarray]:
    """The robot-frame windows of cells ``(rows, cols)`` of ``terrain`` (layers ``cells``
    ``[C, H, W]``) at ``headings`` (radians, one per cell or one for all): ``[N, C, w, w]``
    float32 cells (window row ``a`` = rotated row ``p − w//2 + a``, i.e. rows run to the
    left of the heading, columns along it) and ``[N, w, w]`` off-map flags."""
    rows = np.ascontiguousarray(rows, dtype=np.int64)
    cols = np.ascontiguousarray(cols, dtype=np.int64)
    headings = np.ascontiguousarray(np.broadcast_to(np.asarray(headings, dtype=np.float64), rows.shape))
    pivot_row, pivot_col = pivot(terrain)
    values, outside = _sample_windows(np.ascontiguousarray(cells, dtype=np.float32), pivot_row, pivot_col,
                                      headings, rows, cols, window, ahead)
    count = rows.shape[0]
    values = values.reshape(cells.shape[0], count, window, window).transpose(1, 0, 2, 3)
    return np.ascontiguousarray(values), outside.reshape(count, window, window)


# --- selection ------------------------------------------------------------------------------

def heading_bins(heading: str | int, count: int) -> list[int]:
    """The bins a ``heading`` selection needs: every bin for ``"min"`` and ``"all"``, else the
    one bin (an integer in ``0 … count−1``); a clear ModelError otherwise."""
    if isinstance(heading, str):
        if heading in ("min", "all"):
            return list(range(count))
        raise ModelError(f"heading must be 'min', 'all' or a bin index 0..{count - 1}, got {heading!r}")
    if isinstance(heading, bool) or not isinstance(heading, (int, np.integer)):
        raise ModelError(f"heading must be 'min', 'all' or a bin index 0..{count - 1}, got {heading!r}")
    if not 0 <= heading < count:
        kind = "an unoriented model has the one bin 0" if count == 1 else f"the model has {count} heading bins"
        raise ModelError(f"heading bin {heading} out of range ({kind}: 0..{count - 1})")
    return [int(heading)]


def select_heading(per_bin: Iterable[np.ndarray], heading: str | int, count: int) -> np.ndarray:
    """Reduce the costmaps of the bins :func:`heading_bins` names, in order, to the selection.

    Each item is ``[L, H, W]``: layer 0 the mean cost, further layers (e.g. σ) riding along.
    ``"min"``: per cell the bin with the least mean (NaN bins skipped, ties to the lower bin;
    NaN where every bin is NaN) and every layer of that bin, ``[L, H, W]``; ``"all"``:
    ``[K, L, H, W]`` (``count`` = K bins); a bin index: that bin's ``[L, H, W]``. Streams:
    ``"min"`` holds two bins at a time, never ``K``."""
    items: Iterator[np.ndarray] = iter(per_bin)
    first = next(items)
    if heading == "all":
        stack = np.empty((count, *first.shape), dtype=np.float32)
        stack[0] = first
        for k, values in enumerate(items, start=1):
            stack[k] = values
        return stack
    best = np.array(first, dtype=np.float32, copy=True)
    for values in items:
        better = values[0] < best[0]
        better |= np.isnan(best[0]) & ~np.isnan(values[0])
        best[:, better] = values[:, better]
    return best


def costmap_request(model, terrain: TerrainMap, heading: str | int, layers: Sequence[str] | None,
                    headings: int | None) -> tuple[tuple[str, ...], int, list[int]]:
    """What a costmap call asks of a heading-aware ``model`` (its ``name``, ``layer_names``,
    ``headings`` and ``check_map``): the layer names (default all; a clear error for one it lacks),
    K and the bins of the ``heading`` selection; the map checked against the model, and an ``"all"``
    selection (σ doubling it) against the output budget first."""
    from costmodel.core.budget import check_output_values

    names = tuple(model.layer_names) if layers is None else tuple(layers)
    for name in names:
        if name not in model.layer_names:
            raise no_layer(name, model.name)
    count = heading_count(headings, model.headings)
    bins = heading_bins(heading, count)
    model.check_map(terrain)
    if heading == "all":
        check_output_values(count * terrain.shape[0] * terrain.shape[1] * (2 if "sigma" in names else 1),
                            f"costmap of {count} headings")
    return names, count, bins


def no_layer(layer: str, name: str) -> ModelError:
    """The error for a layer a model does not have."""
    if layer == "sigma":
        return ModelError(f"model {name!r} is a single network and has no sigma layer "
                          "(σ comes from an ensemble); ask for layer 'mean'")
    return ModelError(f"layer must be 'mean' or 'sigma', got {layer!r}")

