"""Planning results: a path in cells (:class:`PlannedPath`); :mod:`planner.geometry` places cells in
the world."""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np



@dataclass(frozen=True)
class PlannedPath:
    """A planned path on a costmap, start to goal.

    ``cells`` is ``[K, 2]`` int64 (row, col), the grid cells the path visits in order. For a
    grid planner consecutive cells are 4- or 8-neighbours; for an OMPL planner they are the
    cells the polyline ``points`` crosses, in order. ``points`` is ``[M, 2]`` float64 in cell
    coordinates (row, col; the centre of cell (r, c) is the point (r, c), the cell spans
    ±0.5): the cell centres for a grid path, the polyline vertices for an OMPL path.
    ``cost`` is the path's cost under ``objective`` (``inf`` when not found); ``expanded`` the
    number of nodes the search expanded (grid) or of motions it measured (OMPL);
    ``seconds`` the wall time of the search. ``found`` is False when there is no path (or the
    time limit ran out first); ``message`` says why.
    """

    cells: np.ndarray
    cost: float
    expanded: int
    seconds: float
    found: bool = True
    message: str = ""
    objective: str = "cell_sum"
    method: str = "astar"
    points: np.ndarray = field(default=None)  # type: ignore[arg-type]  # filled in by __post_init__

    def __post_init__(self) -> None:
        if self.points is None:
            object.__setattr__(self, "points", np.asarray(self.cells, dtype=np.float64).reshape(-1, 2))

    @classmethod
    def not_found(cls, message: str, *, expanded: int, seconds: float, objective: str,
                  method: str) -> "PlannedPath":
        """The result when there is no path (or the time ran out): no cells, cost inf."""
        return cls(cells=np.empty((0, 2), dtype=np.int64), cost=float("inf"), expanded=expanded,
                   seconds=seconds, found=False, message=message, objective=objective,
                   method=method, points=np.empty((0, 2)))

    def __len__(self) -> int:
        return len(self.cells)

    def to_dict(self) -> dict:
        """JSON-ready summary: cells as ``[[row, col], ...]``, cost, statistics."""
        return {
            "found": self.found,
            "message": self.message,
            "objective": self.objective,
            "method": self.method,
            "cost": float(self.cost) if self.found else None,
            "expanded": int(self.expanded),
            "seconds": float(self.seconds),
            "cells": np.asarray(self.cells).tolist(),
            "points": np.asarray(self.points).tolist(),
        }

