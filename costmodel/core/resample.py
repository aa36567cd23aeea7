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

:func:`model_costmap` scores a map at any resolution with a model trained at another, and
:func:`runs_at_resolution` brings training runs to a robot's grid.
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

# Relative difference below which two resolutions are the same grid (what resample() leaves
# as it is); scoring and training accept the wider costmodel.model.cost_model.RESOLUTION_TOLERANCE.
SAME_RESOLUTION = 1e-9
_EDGE = 1e-9       # a source centre this close (in target cells) to an edge goes to the upper cell
_COVER = 1e-6      # extent / resolution this close to a whole number of cells is that number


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
        if abs(ratio - 1.0) <= SAME_RESOLUTION:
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

    ``shape``: the target grid's ``(rows, cols)`` (default: the fewest cells covering the map);
    ``max_layers``: layers aggregated by their maximum when coarsening (default elevation; all
    others by their mean). The same resolution gives a copy. The target size is checked
    against the cell budget before anything is allocated.
    """
    resolution = _check_resolution(resolution)
    if shape is None:
        shape = (covering_cells(terrain.shape[0], terrain.resolution, resolution),
                 covering_cells(terrain.shape[1], terrain.resolution, resolution))
    maxima = set(max_layers)
    layers = {name: resample_array(values, terrain.resolution, resolution, shape,
                                   how="max" if name in maxima else "mean")
              for name, values in terrain.layers.items()}
    return TerrainMap(layers, resolution, terrain.origin_x, terrain.origin_y, terrain.frame)


def same_resolution(a: float, b: float, tolerance: float) -> bool:
    """Whether resolutions ``a`` and ``b`` differ by at most ``tolerance`` relative to ``b``."""
    return abs(a - b) <= tolerance * b


def model_costmap(model, terrain: TerrainMap, *, resample_back: bool = False, device: str | None = None,
                  heading: str | int = "min", layer: str = "mean") -> tuple[np.ndarray, TerrainMap]:
    """Score ``terrain`` with ``model`` whatever the map's resolution: ``(costs, grid)``.

    A map at the model's resolution (within ``costmodel.model.cost_model.RESOLUTION_TOLERANCE``) is
    scored as it is. Otherwise it is resampled to the model's resolution (:func:`resample`,
    anchored at the map's origin, in its frame) and the costmap comes back on that grid;
    with ``resample_back`` it is moved back onto the map's own grid (nearest cell when the map
    is finer than the model, the mean when coarser; the module's rules). ``grid`` is the map
    the costs lie on (its layers on that grid): what outputs put the cost layer beside.
    ``model`` is a :class:`costmodel.model.cost_model.CostModel` (anything with ``resolution`` and
    ``costmap(terrain, heading=..., layer=..., device=...)``); ``heading`` and ``layer`` select
    as there (``[K, H, W]`` for ``heading="all"``, each bin resampled back on its own).
    """
    layers, grid = model_costmap_layers(model, terrain, resample_back=resample_back, device=device, heading=heading,
                                        score=lambda scored: {layer: model.costmap(scored, heading=heading, layer=layer,
                                                                                   device=device)})
    return layers[layer], grid


def model_costmap_layers(model, terrain: TerrainMap, *, resample_back: bool = False, device: str | None = None,
                         heading: str | int = "min", score=None) -> tuple[dict, TerrainMap]:
    """:func:`model_costmap` of every layer at once: ``({"mean": ..., "sigma": ... or None},
    grid)`` from one pass of ``model.costmap_layers`` (``score(scored_map)`` replaces that pass)."""
    from costmodel.model.cost_model import RESOLUTION_TOLERANCE

    if score is None:
        score = lambda scored: model.costmap_layers(scored, heading=heading, device=device)  # noqa: E731 - a one-line scorer
    if same_resolution(terrain.resolution, model.resolution, RESOLUTION_TOLERANCE):
        return score(terrain), terrain
    scored = resample(terrain, model.resolution)
    layers = score(scored)
    if not resample_back:
        return layers, scored
    return ({name: None if values is None else
             resample_array(values, scored.resolution, terrain.resolution, terrain.shape, how="mean")
             for name, values in layers.items()}, terrain)


def runs_at_resolution(runs: Sequence[Run], resolution: float) -> list[Run]:
    """``runs`` with every map whose resolution differs from ``resolution`` (beyond
    ``costmodel.model.cost_model.RESOLUTION_TOLERANCE``) resampled to it (:func:`resample`); trajectories
    and costs are world quantities and stay as they are. Runs already on the grid are kept
    (the same objects)."""
    from costmodel.model.cost_model import RESOLUTION_TOLERANCE

    return [run if same_resolution(run.map.resolution, resolution, RESOLUTION_TOLERANCE)
            else replace(run, map=resample(run.map, resolution)) for run in runs]
