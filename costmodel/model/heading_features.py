"""Heading-aware geometric features of (cell, heading θ), cheap on a whole map and exact per pose.

The linear part of ``terrex-residual-v1`` (``costmodel.model.residual``) is ``w · f(cell, θ) + b``
with the seven features of the fitted linear baseline (``costmodel.experiments.geometric``) and two
of the footprint's diagonals, here defined from **map-frame fields computed once per map** so that a pose at a continuous yaw and
every cell of a ``[K, H, W]`` costmap are a few bilinear reads and multiply-adds each:

* the **footprint box**: a square of ``n_f`` cells (the odd count nearest the footprint's mean
  side, (length + width) / 2) centred on the cell; over it the least-squares plane of the
  elevation gives the map-frame gradient ``g = (g_x, g_y)`` (rise per metre along +x = columns,
  +y = rows), the box mean ``level`` and the RMS residual about the plane, ``roughness``;
* the **strip field**: the elevation's mean over a square of ``n_w`` cells (the odd count nearest
  the robot's width), what the strip ahead holds across its width;

and per (cell, θ), with ``u = (cos θ, sin θ)`` the heading and ``v = (−sin θ, cos θ)`` its left:

* ``pitch_slope`` = |g · u|, ``roll_slope`` = |g · v|, ``roughness`` (heading-free);
* ``step_up`` / ``step_down``: the highest rise / deepest drop of the strip field at the points
  ``d · u`` ahead, ``d`` from length / 2 to :data:`AHEAD_M` in steps of one cell, above / below
  the cell's ``level``;
* ``slope_ahead`` = |g(p) · u| and ``roughness_ahead`` = roughness(p) at the strip's middle
  point ``p`` (``d`` halfway);
* ``diagonal_rise`` and ``twist``, what a legged robot's diagonals feel: with ``FL, FR, RL, RR``
  the ``level`` field at the footprint's corners ``±(length/2) u ± (width/2) v``,
  max(|FL − RR|, |FR − RL|) and |FL − FR − RL + RR|, each over the footprint's diagonal (metres
  per metre). (Of the corner fields tried — the raw elevation and boxes of 3 … 11 cells, at
  0.5 … 1.2 × the corners — the smoother and farther the better on spot's training runs, by
  two-fold cross-validation of the linear fit on bench/floor_curve.py's training runs 4-11; the
  ``level`` box at the corners themselves was taken, the fields already computed.)

Points between cells are read bilinearly (cell coordinates: the centre of cell ``(r, c)`` is
the point ``(r, c)``, ``u`` moves ``cos θ`` columns and ``sin θ`` rows); points off the map are
clamped to its edge, and the box filters replicate the edge (``mode="nearest"``) — the map's
borders have features like every other cell. **Unknown cells** (NaN elevation) take the
elevation of the nearest known cell before anything else (as the linear baseline does; a map
with no known cell: 0 m), so features are finite everywhere; a model that uses them scores NaN
where its own window rule says so. One kernel, :func:`_features_at`, computes a (cell, θ) for
both :func:`pose_features` (continuous yaw, one per cell) and :func:`dense_linear` (every cell
at each of K headings, the linear combination taken in place so no ``[K, F, H, W]`` is held).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numba import njit
from scipy import ndimage

from costmodel.core.terrain_map import ELEVATION, TerrainMap

HEADING_FEATURES_ID = "terrex-heading-features-v1"
FEATURES = ("pitch_slope", "roll_slope", "roughness", "step_up", "step_down", "slope_ahead", "roughness_ahead",
            "diagonal_rise", "twist")
AHEAD_M = 1.0   # the strip ahead reaches this far in front of the cell (as the linear baseline's)


@dataclass(frozen=True)
class FeatureFields:
    """The map-frame fields of one map (module docstring) and the points ahead, in cells along
    the heading."""

    padded: np.ndarray   # float32 [5, H + 2m, W + 2m]: g_x, g_y (rise per metre), roughness, level,
                         # strip (metres), edge-padded by the margin m
    margin: int
    ahead: np.ndarray    # float64 [P]: distances of the strip's points, cells
    middle: float        # the strip's middle point, cells
    corners: np.ndarray  # float64 [3]: the footprint's half length and half width (cells), its diagonal (m)


def filled_elevation(terrain: TerrainMap) -> np.ndarray:
    """The map's elevation (float64), :func:`fill_unknown`."""
    return fill_unknown(np.asarray(terrain.layer(ELEVATION), dtype=np.float64))


def fill_unknown(elevation: np.ndarray) -> np.ndarray:
    """``elevation`` with each unknown (non-finite) cell given the elevation of the nearest known
    cell (all unknown: zeros); the fitted linear baseline's rule too."""
    unknown = ~np.isfinite(elevation)
    if not unknown.any():
        return elevation
    if unknown.all():
        return np.zeros_like(elevation)
    index = ndimage.distance_transform_edt(unknown, return_distances=False, return_indices=True)
    return elevation[tuple(index)]


def _odd_cells(metres: float, resolution: float) -> int:
    n = max(1, int(round(metres / resolution)))
    return n if n % 2 else n + 1


def feature_fields(terrain: TerrainMap, footprint: tuple[float, float]) -> FeatureFields:
    """The fields of ``terrain`` for a robot of ``footprint`` (length, width) metres."""
    resolution = terrain.resolution
    length, width = footprint
    z = filled_elevation(terrain)
    z = z - (float(z.mean()) if z.size else 0.0)   # centred: the roughness's variance loses no digits
    n_f = _odd_cells((length + width) / 2, resolution)
    offsets = (np.arange(n_f) - n_f // 2) * resolution             # metres, symmetric about 0
    ramp_norm = float(np.sum(offsets ** 2))
    mean = ndimage.uniform_filter(z, n_f, mode="nearest")
    # Σ u·z over the box (ramp along one axis, box sum along the other) / Σ u² = the plane's slope
    # (the box's coordinates are centred and orthogonal, so the three fits separate)
    gx = ndimage.correlate1d(ndimage.uniform_filter1d(z, n_f, axis=0, mode="nearest"), offsets, axis=1,
                             mode="nearest") / ramp_norm
    gy = ndimage.correlate1d(ndimage.uniform_filter1d(z, n_f, axis=1, mode="nearest"), offsets, axis=0,
                             mode="nearest") / ramp_norm
    spread = ramp_norm / n_f                                         # mean of u² over the box
    variance = ndimage.uniform_filter(z * z, n_f, mode="nearest") - mean ** 2 - (gx ** 2 + gy ** 2) * spread
    roughness = np.sqrt(np.maximum(variance, 0.0))
    strip = ndimage.uniform_filter(z, _odd_cells(width, resolution), mode="nearest")
    start, end = length / 2 / resolution, max(AHEAD_M, length / 2 + resolution) / resolution
    ahead = np.arange(start, end + 1e-9, 1.0)
    # edge-padded by the farthest read (+ 2 cells), so every read lies on the padded fields
    reach = max(float(ahead[-1]), math.hypot(length, width) / 2 / resolution)
    margin = int(math.ceil(reach)) + 2
    stack = np.pad(np.stack([gx, gy, roughness, mean, strip]), ((0, 0), (margin, margin), (margin, margin)),
                   mode="edge")
    corners = np.array([length / 2 / resolution, width / 2 / resolution, math.hypot(length, width)])
    return FeatureFields(np.ascontiguousarray(stack, dtype=np.float32), margin, ahead, float((start + end) / 2), corners)


# One read rule for both paths: a point at integer cell (r, c) plus an offset (dr, dc) cells is read
# from the edge-padded field at r + floor(dr), c + floor(dc) with fractions dr − floor(dr),
# dc − floor(dc) (edge padding + bilinear = clamping the point to the map, exactly), so a pose and
# a costmap's cell at the same heading do the same arithmetic.

@njit(cache=True, nogil=True)
def _split(offset: float) -> tuple[int, float]:
    whole = math.floor(offset)
    return int(whole), offset - whole


@njit(cache=True, nogil=True)
def _read(field: np.ndarray, row: int, col: int, fr: np.float32, fc: np.float32) -> np.float32:
    """The padded ``field`` between cells ``(row, col)`` and ``(row + 1, col + 1)`` (float32)."""
    a, b = field[row, col], field[row, col + 1]
    c, d = field[row + 1, col], field[row + 1, col + 1]
    top = a + fc * (b - a)
    bottom = c + fc * (d - c)
    return top + fr * (bottom - top)


@njit(cache=True, nogil=True)
def _read_row(top_left: np.ndarray, top_right: np.ndarray, bottom_left: np.ndarray, bottom_right: np.ndarray,
              fr: np.float32, fc: np.float32, out: np.ndarray) -> None:
    """:func:`_read` along a row: the four corners' rows as views (same arithmetic, vectorised)."""
    for col in range(out.size):
        top = top_left[col] + fc * (top_right[col] - top_left[col])
        bottom = bottom_left[col] + fc * (bottom_right[col] - bottom_left[col])
        out[col] = top + fr * (bottom - top)


@njit(cache=True, nogil=True)
def _plan(cos: float, sin: float, ahead: np.ndarray, middle: float, corners: np.ndarray):
    """The reads at heading ``(cos, sin)``: field index, whole and fractional row and column
    offsets of each — the strip at the points ahead, g_x, g_y and the roughness at the middle
    point, the level at the corners FL, FR, RL, RR."""
    a, b = corners[0], corners[1]
    n = ahead.size
    field = np.empty(n + 7, dtype=np.int64)
    offsets = np.empty((n + 7, 2))
    for p in range(n):
        field[p], offsets[p, 0], offsets[p, 1] = 4, ahead[p] * sin, ahead[p] * cos
    for q in range(3):
        field[n + q], offsets[n + q, 0], offsets[n + q, 1] = q, middle * sin, middle * cos
    signs = ((1.0, 1.0), (1.0, -1.0), (-1.0, 1.0), (-1.0, -1.0))
    for q in range(4):
        along, left = signs[q][0] * a, signs[q][1] * b
        field[n + 3 + q] = 3
        offsets[n + 3 + q, 0], offsets[n + 3 + q, 1] = along * sin + left * cos, along * cos - left * sin
    whole = np.empty((n + 7, 2), dtype=np.int64)
    frac = np.empty((n + 7, 2), dtype=np.float32)
    for p in range(n + 7):
        for axis in range(2):
            whole[p, axis], frac[p, axis] = _split(offsets[p, axis])
    return field, whole, frac


@njit(cache=True, nogil=True)
def _combine(centre: np.ndarray, cos: np.float32, sin: np.float32, reads: np.ndarray, n: int, diagonal: float,
             out: np.ndarray) -> None:
    """The features (:data:`FEATURES`) ``out`` ``[F, L]`` of ``L`` cells at one heading from their
    own fields ``centre`` ``[4, L]`` (g_x, g_y, roughness, level) and the reads ``[n + 7, L]`` of
    :func:`_plan` (``n`` points ahead); one feature at a time over the cells (vectorised)."""
    lanes = centre.shape[1]
    for m in range(lanes):
        out[3, m] = reads[0, m]
        out[4, m] = reads[0, m]
    for p in range(1, n):
        for m in range(lanes):
            out[3, m] = max(out[3, m], reads[p, m])
            out[4, m] = min(out[4, m], reads[p, m])
    for m in range(lanes):
        gx, gy, level = centre[0, m], centre[1, m], centre[3, m]
        fl, fr, rl, rr = reads[n + 3, m], reads[n + 4, m], reads[n + 5, m], reads[n + 6, m]
        out[0, m] = abs(gx * cos + gy * sin)
        out[1, m] = abs(-gx * sin + gy * cos)
        out[2, m] = centre[2, m]
        out[3, m] = out[3, m] - level
        out[4, m] = level - out[4, m]
        out[5, m] = abs(reads[n, m] * cos + reads[n + 1, m] * sin)
        out[6, m] = reads[n + 2, m]
        out[7, m] = max(abs(fl - rr), abs(fr - rl)) / diagonal
        out[8, m] = abs(fl - fr - rl + rr) / diagonal


@njit(cache=True, nogil=True)
def _pose_kernel(padded, margin, rows, cols, cos, sin, ahead, middle, corners, out):
    n = ahead.size
    reads = np.empty((n + 7, 1), dtype=np.float32)
    centre = np.empty((4, 1), dtype=np.float32)
    values = np.empty((out.shape[1], 1), dtype=np.float32)
    for m in range(rows.size):
        field, whole, frac = _plan(cos[m], sin[m], ahead, middle, corners)
        r, c = rows[m] + margin, cols[m] + margin
        for p in range(n + 7):
            reads[p, 0] = _read(padded[field[p]], r + whole[p, 0], c + whole[p, 1], frac[p, 0], frac[p, 1])
        for f in range(4):
            centre[f, 0] = padded[f, r, c]
        _combine(centre, np.float32(cos[m]), np.float32(sin[m]), reads, n, np.float32(corners[2]), values)
        out[m] = values[:, 0]


@njit(cache=True, nogil=True)
def _dense_kernel(padded, margin, row0, cos, sin, ahead, middle, corners, weights, intercept, offset, least, out):
    """Rows ``row0 …`` of the map: ``float32(w · f + b) + offset`` per bin into ``out[k]``, or with
    ``least`` the least over the bins into ``out[0]`` (strictly less: ties to the lower bin)."""
    rows, width = out.shape[1], out.shape[2]
    n = ahead.size
    reads = np.empty((n + 7, width), dtype=np.float32)      # one map row's reads, read by read
    centre = np.empty((4, width), dtype=np.float32)
    values = np.empty((weights.size, width), dtype=np.float32)
    total = np.empty(width)
    for k in range(cos.size):
        field, whole, frac = _plan(cos[k], sin[k], ahead, middle, corners)
        for row in range(rows):
            r = row0 + row + margin
            for p in range(n + 7):
                source = padded[field[p]]
                i, j = r + whole[p, 0], margin + whole[p, 1]
                _read_row(source[i, j:j + width], source[i, j + 1:j + 1 + width], source[i + 1, j:j + width],
                          source[i + 1, j + 1:j + 1 + width], frac[p, 0], frac[p, 1], reads[p])
            for f in range(4):
                centre[f] = padded[f, r, margin:margin + width]
            _combine(centre, np.float32(cos[k]), np.float32(sin[k]), reads, n, np.float32(corners[2]), values)
            total[:] = intercept
            for f in range(weights.size):
                for col in range(width):
                    total[col] += weights[f] * values[f, col]
            shift = offset[row0 + row]
            if not least:
                for col in range(width):
                    out[k, row, col] = np.float32(total[col]) + shift[col]
            elif k == 0:
                for col in range(width):
                    out[0, row, col] = np.float32(total[col]) + shift[col]
            else:
                for col in range(width):
                    value = np.float32(total[col]) + shift[col]
                    if value < out[0, row, col]:
                        out[0, row, col] = value


def pose_features(fields: FeatureFields, rows: np.ndarray, cols: np.ndarray, yaw: np.ndarray | float) -> np.ndarray:
    """Features of cells ``(rows[n], cols[n])`` (on the map) at headings ``yaw`` (radians,
    counter-clockwise from +x; one per cell or one for all): ``[N, len(FEATURES)]`` (float32
    arithmetic, as the costmap's, returned as float64)."""
    rows = np.ascontiguousarray(rows, dtype=np.int64)
    cols = np.ascontiguousarray(cols, dtype=np.int64)
    yaw = np.broadcast_to(np.asarray(yaw, dtype=np.float64), rows.shape)
    out = np.empty((rows.size, len(FEATURES)), dtype=np.float64)
    _pose_kernel(fields.padded, fields.margin, rows, cols, np.cos(yaw), np.sin(yaw), fields.ahead, fields.middle,
                 fields.corners, out)
    return out


def linear_value(features: np.ndarray, weights: np.ndarray, intercept: float) -> np.ndarray:
    """``w · f + b`` of features ``[N, F]``, summed in the order :func:`dense_linear` sums."""
    total = np.full(features.shape[0], float(intercept))
    for f in range(features.shape[1]):
        total += weights[f] * features[:, f]
    return total


def dense_linear(fields: FeatureFields, headings: np.ndarray, weights: np.ndarray, intercept: float, *,
                 offset: np.ndarray | None = None, least: bool = False, rows: tuple[int, int] | None = None,
                 out: np.ndarray | None = None) -> np.ndarray:
    """``w · f(cell, θ_k) + b`` of every cell at each heading of ``headings`` (radians): float32
    ``[K, H, W]``; equal to :func:`linear_value` of :func:`pose_features` at ``θ_k`` (the features
    in float32, summed in float64, rounded once). ``offset`` (float32 ``[H, W]``, NaN where a cell
    has no cost) is added after the rounding; ``least``: only the least over the bins,
    ``[1, H, W]``; ``rows``: only map rows ``start … stop − 1``; ``out``: written into."""
    headings = np.asarray(headings, dtype=np.float64).reshape(-1)
    height, width = (size - 2 * fields.margin for size in fields.padded.shape[1:])
    start, stop = rows if rows is not None else (0, height)
    if out is None:
        out = np.empty((1 if least else headings.size, stop - start, width), dtype=np.float32)
    shift = np.zeros((height, width), dtype=np.float32) if offset is None else offset
    _dense_kernel(fields.padded, fields.margin, start, np.cos(headings), np.sin(headings), fields.ahead, fields.middle,
                  fields.corners, np.ascontiguousarray(weights, dtype=np.float64), float(intercept), shift, least, out)
    return out
