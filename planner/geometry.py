"""Where a grid lies in the world: the Terrex map convention (SPEC §3), written once.

Cell ``(0, 0)`` is the lower-left corner of the grid; rows grow with y, columns with x. Cell
``(row, col)`` spans ``x ∈ [origin_x + col·resolution, origin_x + (col + 1)·resolution)`` and
likewise y with ``row``; its centre is ``x = origin_x + (col + 0.5)·resolution``,
``y = origin_y + (row + 0.5)·resolution`` (metres, in ``frame``). A point on a shared cell edge
belongs to the cell above / to the right.

Both the planner's world conversion (:func:`planner.plan_world`) and
``costmodel.core.terrain_map.TerrainMap`` use this class, so this module imports only numpy
(no numba, no search code): ``costmodel.core`` may import it and nothing else of ``planner``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from planner.errors import PlanningError


@dataclass(frozen=True)
class GridGeometry:
    """Square cells of ``resolution`` metres whose corner ``(0, 0)`` is at ``(origin_x, origin_y)``
    metres in ``frame`` (the Terrex map convention; module docstring).

    The shape of the grid is not part of it: the methods that need it take ``shape = (H, W)``
    cells (a costmap's last two dimensions, a map's ``shape``).
    """

    resolution: float
    origin_x: float = 0.0
    origin_y: float = 0.0
    frame: str = "map"

    def __post_init__(self) -> None:
        try:
            resolution_ok = math.isfinite(self.resolution) and self.resolution > 0
            origin_ok = math.isfinite(self.origin_x) and math.isfinite(self.origin_y)
        except TypeError:
            raise PlanningError(f"resolution and origin must be numbers (metres), got "
                                f"{self.resolution!r}, ({self.origin_x!r}, {self.origin_y!r})") from None
        if not resolution_ok:
            raise PlanningError(f"resolution must be a positive number of metres, got {self.resolution!r}")
        if not origin_ok:
            raise PlanningError(f"origin must be finite, got ({self.origin_x!r}, {self.origin_y!r})")

    def cell_centers(self, rows: np.ndarray | float, cols: np.ndarray | float) -> tuple[np.ndarray, np.ndarray]:
        """World ``(x, y)`` in metres (float64) of the centres of cells ``(rows, cols)``; fractional
        indices give the points between centres (cell coordinates: the centre of cell (r, c) is
        the point (r, c))."""
        rows = np.asarray(rows, dtype=np.float64)
        cols = np.asarray(cols, dtype=np.float64)
        return (self.origin_x + (cols + 0.5) * self.resolution,
                self.origin_y + (rows + 0.5) * self.resolution)

    def cell_points_to_world(self, points: np.ndarray) -> np.ndarray:
        """``[K, 2]`` (row, col) cell coordinates (a path's ``points``) → ``[K, 2]`` (x, y) metres."""
        points = np.asarray(points, dtype=np.float64).reshape(-1, 2)
        x, y = self.cell_centers(points[:, 0], points[:, 1])
        return np.stack([x, y], axis=1)

    def world_to_cell_coordinates(self, x: np.ndarray | float,
                                  y: np.ndarray | float) -> tuple[np.ndarray, np.ndarray]:
        """Fractional ``(rows, cols)`` (float64) of world points ``(x, y)`` metres in cell
        coordinates, the inverse of :meth:`cell_centers`: the centre of cell ``(r, c)`` is the point
        ``(r, c)`` and the cell spans ``[r - 0.5, r + 0.5) × [c - 0.5, c + 0.5)`` (the indices
        ``scipy.ndimage.map_coordinates`` interpolates a layer at; :meth:`world_to_cell` is their
        ``floor(· + 0.5)``). The points may lie off any grid."""
        rows, cols = self._cell_offsets(x, y)
        return rows - 0.5, cols - 0.5

    def world_to_cell(self, x: np.ndarray | float, y: np.ndarray | float) -> tuple[np.ndarray, np.ndarray]:
        """Integer (int64) ``(rows, cols)`` of the cells holding world points ``(x, y)`` metres,
        ``floor`` of the offset in cells; they may lie off any grid (see :meth:`contains_cell`).
        Non-finite or astronomically far points give meaningless integers: use :meth:`cell_on_map`
        for a single point from outside."""
        rows, cols = self._cell_offsets(x, y)
        return np.floor(rows).astype(np.int64), np.floor(cols).astype(np.int64)

    def cell_on_map(self, shape: tuple[int, int], x: float, y: float, name: str = "point") -> tuple[int, int]:
        """The ``(row, col)`` of the cell holding world point ``(x, y)`` metres on a grid of
        ``shape`` cells; :class:`PlanningError` naming ``name`` and the grid's extent when the point
        is not two finite numbers or lies off the grid."""
        try:
            x, y = float(x), float(y)
        except (TypeError, ValueError):
            raise PlanningError(f"{name} must be two numbers (x, y) in metres, got {(x, y)!r}") from None
        if not (math.isfinite(x) and math.isfinite(y)):
            raise PlanningError(f"{name} ({x}, {y}) must be finite")
        row, col = (float(v) for v in self._cell_offsets(x, y))
        if not (0 <= row < shape[0] and 0 <= col < shape[1]):  # compared as floats: 1e308 / 0.075 is inf
            left, right, bottom, top = self.extent(shape)
            raise PlanningError(f"{name} ({x:g}, {y:g}) m is off the map, which spans x {left:g}..{right:g} m, "
                                f"y {bottom:g}..{top:g} m")
        return math.floor(row), math.floor(col)

    def contains_cell(self, shape: tuple[int, int], rows: np.ndarray, cols: np.ndarray) -> np.ndarray:
        """Boolean mask: which cells ``(rows, cols)`` lie on a grid of ``shape = (H, W)`` cells."""
        rows = np.asarray(rows)
        cols = np.asarray(cols)
        return (rows >= 0) & (rows < shape[0]) & (cols >= 0) & (cols < shape[1])

    def extent(self, shape: tuple[int, int]) -> tuple[float, float, float, float]:
        """``(left, right, bottom, top)`` metres of a grid of ``shape = (H, W)`` cells: the outer
        edges of its corner cells (``matplotlib``'s ``imshow(extent=...)`` order)."""
        return (self.origin_x, self.origin_x + shape[1] * self.resolution,
                self.origin_y, self.origin_y + shape[0] * self.resolution)

    def _cell_offsets(self, x: np.ndarray | float, y: np.ndarray | float) -> tuple[np.ndarray, np.ndarray]:
        """``(rows, cols)`` as float64 offsets from the origin in cells (cell (r, c) spans [r, r + 1) × [c, c + 1))."""
        return ((np.asarray(y, dtype=np.float64) - self.origin_y) / self.resolution,
                (np.asarray(x, dtype=np.float64) - self.origin_x) / self.resolution)
