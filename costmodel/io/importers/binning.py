"""Binning of scattered samples to the maximal elevation per cell of a world-aligned grid.

Used for point clouds and for resampling maps (each source cell centre is one sample), so
that every imported map means the same thing: the highest thing observed in each cell
(SPEC §1).
"""

from __future__ import annotations

import numpy as np

from costmodel.core.budget import check_map_cells
from costmodel.core.errors import MapError
from costmodel.core.terrain_map import ELEVATION, TerrainMap


def bin_max(x: np.ndarray, y: np.ndarray, z: np.ndarray, resolution: float, *,
            origin: tuple[float, float] | None = None, shape: tuple[int, int] | None = None,
            values: dict[str, np.ndarray] | None = None, frame: str = "map") -> TerrainMap:
    """A map whose ``elevation`` is the maximal ``z`` of the samples in each cell.

    Samples are world points ``(x, y, z)`` in metres; those with a non-finite coordinate are
    dropped. Without ``origin`` the grid is world-aligned: cell edges lie at integer
    multiples of ``resolution`` and the origin is ``floor(min / resolution) * resolution``;
    without ``shape`` the grid just covers all samples. With ``origin`` and ``shape`` given,
    samples off that grid are dropped. Each extra layer in ``values`` (one value per sample)
    takes the value of the highest sample of the cell. Cells without samples are NaN. The
    grid is checked against the cell budget (``costmodel.core.budget``) before it is allocated: a
    typo in the resolution or a far outlier point would otherwise ask for gigabytes.
    """
    if not (np.isfinite(resolution) and resolution > 0):
        raise MapError(f"resolution must be a positive number of metres, got {resolution}")
    x = np.asarray(x, dtype=np.float64)
    y = np.asarray(y, dtype=np.float64)
    z = np.asarray(z, dtype=np.float64)
    values = {name: np.asarray(v, dtype=np.float64) for name, v in (values or {}).items()}
    if x.size == 0:
        raise MapError("no points to bin (the input holds no points)")
    # heights beyond float32's range would turn into inf in the map: treat them as invalid too
    finite = np.isfinite(x) & np.isfinite(y) & (np.abs(z) <= np.finfo(np.float32).max)
    if not finite.any():
        raise MapError(f"none of the {x.size} points has finite x, y and z")

    # Whole cell indices (as floats, so a far outlier gives a clear error, not an integer
    # overflow), world-aligned first, so that the origin carries no rounding error.
    if origin is None:
        world_cols = np.floor(x[finite] / resolution)
        world_rows = np.floor(y[finite] / resolution)
        origin_x, origin_y = float(world_cols.min()) * resolution, float(world_rows.min()) * resolution
        cols, rows = world_cols - world_cols.min(), world_rows - world_rows.min()
    else:
        origin_x, origin_y = float(origin[0]), float(origin[1])
        cols = np.floor((x[finite] - origin_x) / resolution)
        rows = np.floor((y[finite] - origin_y) / resolution)
    if not (np.isfinite(cols).all() and np.isfinite(rows).all()):
        raise MapError(f"point coordinates are too large for a grid of {resolution} m cells")
    if shape is None:
        if rows.min() < 0 or cols.min() < 0:
            raise MapError("points lie below/left of the given origin; give a shape or a smaller origin")
        shape = (rows.max() + 1, cols.max() + 1)
    if not (shape[0] >= 1 and shape[1] >= 1):
        raise MapError(f"grid shape must be positive, got {shape}")
    check_map_cells(shape[0], shape[1], f"a grid of {resolution:g} m cells (choose a coarser resolution "
                                        f"or crop the input)", layers=1 + len(values))
    height, width = int(shape[0]), int(shape[1])
    inside = (rows >= 0) & (rows < height) & (cols >= 0) & (cols < width)
    if not inside.any():
        raise MapError("no point falls on the requested grid")

    cell = rows[inside].astype(np.int64) * width + cols[inside].astype(np.int64)
    heights = z[finite][inside]
    top = np.full(height * width, -np.inf)
    np.maximum.at(top, cell, heights)
    known = np.isfinite(top)
    elevation = np.where(known, top, np.nan).astype(np.float32).reshape(height, width)
    layers = {ELEVATION: elevation}
    if values:
        # the highest sample of each cell (on a tie, the last such sample in input order)
        winners = np.flatnonzero(heights == top[cell])
        for name, per_point in values.items():
            if per_point.shape != x.shape:
                raise MapError(f"layer {name!r} has {per_point.shape} values for {x.size} points")
            grid = np.full(height * width, np.nan, dtype=np.float32)
            grid[cell[winners]] = per_point[finite][inside][winners]
            layers[name] = grid.reshape(height, width)
    return TerrainMap(layers, resolution, origin_x, origin_y, frame)


def resample_max(terrain: TerrainMap, resolution: float) -> TerrainMap:
    """``terrain`` on a coarser world-aligned grid: the maximal elevation per new cell.

    Each known source cell counts as a sample at its centre (so the new origin is
    ``floor(first centre / resolution) * resolution``); the other layers take the value of
    the highest sample of each new cell. Refining (a smaller ``resolution``) is refused: it
    would leave most new cells without a sample.
    """
    if resolution < terrain.resolution * (1 - 1e-9):
        raise MapError(f"cannot resample a {terrain.resolution} m map to the finer {resolution} m; "
                       f"only coarser resolutions are supported")
    elevation = terrain.layer(ELEVATION)
    rows, cols = np.nonzero(np.isfinite(elevation))
    if rows.size == 0:
        raise MapError(f"layer {ELEVATION!r} is unknown (NaN) in every cell")
    x, y = terrain.cell_centers(rows, cols)
    extras = {name: layer[rows, cols] for name, layer in terrain.layers.items() if name != ELEVATION}
    return bin_max(x, y, elevation[rows, cols], resolution, values=extras, frame=terrain.frame)
