"""Heading-aware geometric features of (cell, heading θ), cheap on a whole map and exact per pose.

The linear part of ``terrex-residual-v1`` (``costmodel.model.residual``) is ``w · f(cell, θ) + b``
with the seven features of the fitted linear baseline (``costmodel.experiments.geometric``) and two
of the footprint's diagonals, here defined from **map-frame fields computed once per map** so that a pose at a continuous yaw and
every cell of a ``[K, H, W]`` costmap are a few bilinear reads and multiply-adds each:

* the **footprint box**: a square of ``n_f`` cells (the odd count nearest the footprint's mean
  side, (length + width) / 2, at least 3) centred on the cell; over it the least-squares plane of the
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
where its own window rule says so. The fields are one pass of box sums over the map
(``costmodel.model.heading_kernels.fields_band``: the plane fit's moments and the boxes at once,
float64 sums stored as float32); the same read and feature arithmetic serves both
:func:`pose_features` (continuous yaw, one per cell) and :func:`dense_linear` (every cell at each
of K headings, the linear combination taken as each cell's features are made, so no
``[K, F, H, W]`` is held).
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np
from scipy import ndimage

from costmodel.core.terrain_map import ELEVATION, TerrainMap
from costmodel.model import heading_kernels as kernels
from costmodel.model.heading_kernels import FIELD_COUNT, fields_band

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


def feature_fields(terrain: TerrainMap, footprint: tuple[float, float], *,
                   map_bands: Callable[[Callable[[int], None], list[int]], None] | None = None,
                   bands: int = 1) -> FeatureFields:
    """The fields of ``terrain`` for a robot of ``footprint`` (length, width) metres; computed in
    ``bands`` bands of rows, handed to ``map_bands(function, starts)`` (default: one after the other;
    the caller's thread pool, e.g. ``costmodel.model.torch_threads.map_single_threaded``)."""
    resolution = terrain.resolution
    length, width = footprint
    z = filled_elevation(terrain)
    z = z - (float(z.mean()) if z.size else 0.0)   # centred: the roughness's variance loses no digits
    n_f = max(3, _odd_cells((length + width) / 2, resolution))   # 3 at least: a plane needs a slope to fit
    start, end = length / 2 / resolution, max(AHEAD_M, length / 2 + resolution) / resolution
    ahead = np.arange(start, end + 1e-9, 1.0)
    # edge-padded by the farthest read (+ 2 cells), so every read lies on the padded fields
    reach = max(float(ahead[-1]), math.hypot(length, width) / 2 / resolution)
    margin = int(math.ceil(reach)) + 2
    height, cols = z.shape
    padded = np.empty((FIELD_COUNT, height + 2 * margin, cols + 2 * margin), dtype=np.float32)
    n_w, ramp = _odd_cells(width, resolution), (np.arange(n_f) - n_f // 2) * resolution
    step = max(1, -(-height // max(1, bands)))

    def band(first: int) -> None:
        fields_band(z, n_f, n_w, ramp, first, min(height, first + step), margin, padded)

    firsts = list(range(0, height, step))
    if map_bands is None:
        for first in firsts:
            band(first)
    else:
        map_bands(band, firsts)
    inner = slice(margin, margin + height)
    padded[:, inner, :margin] = padded[:, inner, margin:margin + 1]
    padded[:, inner, margin + cols:] = padded[:, inner, margin + cols - 1:margin + cols]
    padded[:, :margin] = padded[:, margin:margin + 1]
    padded[:, margin + height:] = padded[:, margin + height - 1:margin + height]
    corners = np.array([length / 2 / resolution, width / 2 / resolution, math.hypot(length, width)])
    return FeatureFields(padded, margin, ahead, float((start + end) / 2), corners)


def pose_features(fields: FeatureFields, rows: np.ndarray, cols: np.ndarray, yaw: np.ndarray | float) -> np.ndarray:
    """Features of cells ``(rows[n], cols[n])`` (on the map) at headings ``yaw`` (radians,
    counter-clockwise from +x; one per cell or one for all): ``[N, len(FEATURES)]`` (float32
    arithmetic, as the costmap's, returned as float64)."""
    rows = np.ascontiguousarray(rows, dtype=np.int64)
    cols = np.ascontiguousarray(cols, dtype=np.int64)
    yaw = np.broadcast_to(np.asarray(yaw, dtype=np.float64), rows.shape)
    out = np.empty((rows.size, len(FEATURES)), dtype=np.float64)
    kernels.pose_features(fields.padded, fields.margin, rows, cols, np.cos(yaw), np.sin(yaw), fields.ahead,
                          fields.middle, fields.corners, out)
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
    kernels.dense_band(fields.padded, fields.margin, start, np.cos(headings), np.sin(headings), fields.ahead,
                       fields.middle, fields.corners, np.ascontiguousarray(weights, dtype=np.float64), float(intercept),
                       shift, least, out)
    return out
