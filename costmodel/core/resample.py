"""Maps, costmaps and runs moved to another resolution, on a grid anchored at the map's origin.

The rules (docs/formats.md, "Resampling"), per axis and so per cell:

* the target grid keeps the source's origin and frame; it has the fewest cells of the new
  ``resolution`` that cover the source map (``ceil(extent / resolution)``, forgiving float
  noise of 1e-6 cell), unless a ``shape`` is given;
* **coarser** target: every source cell belongs to the target cell holding its centre (a
  centre on a shared edge belongs to the upper/right cell, as ``floor`` decides).
  ``elevation`` (and any layer in ``max_layers``) becomes the **maximum** of the known source
  cells, every other layer (``a``, ``b``, costs, ...) their **mean**; a target cell is unknown
  (NaN) in a layer when **more than half** of its source cells are unknown in that layer.
  Source cells past the map's edge (the last target row/column may reach beyond it) count
  as unknown;
* **finer** target: every target cell takes the value of the source cell holding its centre
  (nearest cell); NaN where that centre lies off the source map;
* point clouds are not resampled but binned directly at the wanted resolution
  (``costmodel.io.importers.pointcloud_to_map``: maximal z, colour of the highest point).

:func:`same_grid` is the one rule of when two cell sizes are one grid (within
:data:`RESOLUTION_TOLERANCE`): nothing is resampled then, and a model scores the map as it is.
:func:`runs_at_resolution` brings training runs to a robot's grid; ``costmodel.model.costmaps.score``
scores a map at any resolution with a model trained at another.
"""

from __future__ import annotations

import math
from collections.abc import Iterable, Sequence
from dataclasses import replace

import numpy as np

from costmodel.core.budget import check_map_cells
from costmodel.core.errors import MapError
from costmodel.core.run import Run
from costmodel.core.terrain_map import ELEVATION, TerrainMap

# Two cell sizes this close (relative) are one grid: the float round-off of importers, not a
# different grid (a 1 % change would shift a 16-cell window by 0.16 cells). The only such rule.
RESOLUTION_TOLERANCE = 1e-3
_EDGE = 1e-9       # a source centre this close (in target cells) to an edge goes to the upper cell
_COVER = 1e-6      # extent / resolution this close to a whole number of cells is that number


def same_grid(resolution: float, other: float) -> bool:
    """Whether cell sizes ``resolution`` and ``other`` (m) are one grid: they differ by at most
    :data:`RESOLUTION_TOLERANCE` of the smaller. Maps, runs and models on one grid are used as
    they are; anything else is resampled (or, where that is not allowed, refused)."""
    return abs(resolution - other) <= RESOLUTION_TOLERANCE * min(resolution, other)


def covering_cells(cells: int, resolution: float, new_resolution: float) -> int:
    """The number of ``new_resolution`` cells that cover ``cells`` cells of ``resolution``."""
    return max(1, math.ceil(cells * resolution / new_resolution - _COVER))


def _check_resolution(resolution: float) -> float:
    try:
        value = float(resolution)
    except (TypeError, ValueError):
        raise MapError(f"resolution must be a positive number of metres, got {resolution!r}") from None
    if not (math.isfinite(value) and value > 0):
        raise MapError(f"resolution must be a positive number of metres, got {resolution!r}")
    return value


def _axis_groups(n_source: int, n_target: int, ratio: float) -> tuple[np.ndarray, int]:
    """Aggregation along one axis (``ratio`` = target / source cell size > 1): the start of
    each target cell's run of source cells, and how many source cells (map plus padding past
    its edge) the target cells span."""
    # candidates: at least every source cell whose centre lies below the last target cell's
    # upper edge; searchsorted then keeps exactly those
    needed = max(n_source, math.ceil(n_target * ratio)) + 1
    owner = np.floor((np.arange(needed) + 0.5) / ratio + _EDGE).astype(np.int64)
    needed = int(np.searchsorted(owner, n_target))
    starts = np.searchsorted(owner[:needed], np.arange(n_target))
    return starts, needed


def _nearest(n_source: int, n_target: int, ratio: float) -> np.ndarray:
    """Source index under each target cell's centre (``ratio`` < 1); ``n_source`` = off the map."""
    index = np.floor((np.arange(n_target) + 0.5) * ratio + _EDGE).astype(np.int64)
    return np.minimum(index, n_source)


def resample_array(values: np.ndarray, resolution: float, new_resolution: float, shape: tuple[int, int], *,
                   how: str = "mean") -> np.ndarray:
    """``values`` (``[..., H, W]``, NaN unknown) on cells of ``resolution`` m, moved to a grid of
    ``shape`` cells of ``new_resolution`` m with the same origin: float32 ``[..., *shape]``.

    Coarser: ``how`` = ``"max"`` or ``"mean"`` of the known source cells of each target cell,
    NaN when more than half of them are unknown; finer: the source cell under each target
    cell's centre. Leading dimensions (heading bins) are resampled one by one.
    """
    resolution, new_resolution = _check_resolution(resolution), _check_resolution(new_resolution)
    if how not in ("max", "mean"):
        raise MapError(f"resampling takes how='max' or 'mean', got {how!r}")
    values = np.asarray(values)
    if values.ndim < 2:
        raise MapError(f"values to resample must be at least 2-D [..., H, W], got shape {values.shape}")
    rows, cols = int(shape[0]), int(shape[1])
    check_map_cells(rows, cols, f"map resampled to {new_resolution:g} m cells")
    lead = values.shape[:-2]
    flat = values.reshape((-1,) + values.shape[-2:])
    out = np.empty((flat.shape[0], rows, cols), dtype=np.float32)
    ratio = new_resolution / resolution
    for k, layer in enumerate(flat):
        if same_grid(resolution, new_resolution):
            out[k] = _crop_or_pad(layer, rows, cols)
        elif ratio < 1.0:
            out[k] = _refine(layer, rows, cols, ratio)
        else:
            out[k] = _coarsen(layer, rows, cols, ratio, how)
    return out.reshape(lead + (rows, cols))


def _crop_or_pad(layer: np.ndarray, rows: int, cols: int) -> np.ndarray:
    padded = np.full((max(rows, layer.shape[0]), max(cols, layer.shape[1])), np.nan, dtype=np.float32)
    padded[:layer.shape[0], :layer.shape[1]] = layer
    return padded[:rows, :cols]


def _refine(layer: np.ndarray, rows: int, cols: int, ratio: float) -> np.ndarray:
    h, w = layer.shape
    padded = np.full((h + 1, w + 1), np.nan, dtype=np.float32)
    padded[:h, :w] = layer
    return padded[np.ix_(_nearest(h, rows, ratio), _nearest(w, cols, ratio))]


def _coarsen(layer: np.ndarray, rows: int, cols: int, ratio: float, how: str) -> np.ndarray:
    row_starts, row_span = _axis_groups(layer.shape[0], rows, ratio)
    col_starts, col_span = _axis_groups(layer.shape[1], cols, ratio)
    padded = _crop_or_pad(layer, row_span, col_span).astype(np.float64)
    unknown = np.isnan(padded)
    # source cells per target cell: the product of the run lengths along each axis
    row_len = np.diff(np.append(row_starts, row_span))
    col_len = np.diff(np.append(col_starts, col_span))
    total = row_len[:, None] * col_len[None, :]
    missing = np.add.reduceat(np.add.reduceat(unknown.astype(np.int64), col_starts, axis=1), row_starts, axis=0)
    if how == "max":
        with np.errstate(invalid="ignore"):
            result = np.fmax.reduceat(np.fmax.reduceat(padded, col_starts, axis=1), row_starts, axis=0)
    else:
        sums = np.add.reduceat(np.add.reduceat(np.where(unknown, 0.0, padded), col_starts, axis=1),
                               row_starts, axis=0)
        known = total - missing
        with np.errstate(invalid="ignore", divide="ignore"):
            result = sums / known
    result[2 * missing > total] = np.nan
    return result.astype(np.float32)


def resample(terrain: TerrainMap, resolution: float, *, shape: tuple[int, int] | None = None,
             max_layers: Iterable[str] = (ELEVATION,)) -> TerrainMap:
    """``terrain`` on a grid of ``resolution`` m cells anchored at its origin (module rules).

    ``shape``: the target grid's ``(rows, cols)`` (default: the fewest cells covering the map;
    the map's own on the same grid); ``max_layers``: layers aggregated by their maximum when
    coarsening (default elevation; all others by their mean). The same grid (:func:`same_grid`)
    gives a copy, cropped or padded to ``shape``. The target size is checked against the cell
    budget before anything is allocated.
    """
    resolution = _check_resolution(resolution)
    if shape is None and same_grid(terrain.resolution, resolution):
        shape = terrain.shape
    elif shape is None:
        shape = (covering_cells(terrain.shape[0], terrain.resolution, resolution),
                 covering_cells(terrain.shape[1], terrain.resolution, resolution))
    maxima = set(max_layers)
    layers = {name: resample_array(values, terrain.resolution, resolution, shape,
                                   how="max" if name in maxima else "mean")
              for name, values in terrain.layers.items()}
    return TerrainMap(layers, resolution, terrain.origin_x, terrain.origin_y, terrain.frame)


def runs_at_resolution(runs: Sequence[Run], resolution: float) -> list[Run]:
    """``runs`` with every map not on the grid of ``resolution`` (:func:`same_grid`) resampled to
    it (:func:`resample`); trajectories and costs are world quantities and stay as they are.
    Runs already on the grid are kept (the same objects)."""
    return [run if same_grid(run.map.resolution, resolution) else replace(run, map=resample(run.map, resolution))
            for run in runs]
