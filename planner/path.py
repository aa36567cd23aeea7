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

    ``cost_to_go`` says where the path came from: None (a search for this start and goal),
    ``"computed"`` (walked down the goal's cost-to-go field, computed or extended for this
    request: :mod:`planner.fields`) or ``"cached"`` (walked down a field that was already in the
    cache; ``expanded`` is what this request added to it, 0 when the field already answered).
    ``p_through`` is the probability of getting through (:mod:`planner.failure`: the product of
    the path's cells' 1 − P(stuck)) when a ``p_stuck`` layer was given, else None;
    ``p_unknown`` the number of the path's cells whose P(stuck) is unknown (left out of it).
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
    cost_to_go: str | None = None
    p_through: float | None = None
    p_unknown: int = 0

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
        """JSON-ready summary: cells as ``[[row, col], ...]``, cost, statistics; ``cost_to_go``
        only for a path walked down a field, ``p_through`` and ``p_unknown`` only with p_stuck."""
        extra: dict = {}
        if self.cost_to_go is not None:
            extra["cost_to_go"] = self.cost_to_go
        if self.p_through is not None:
            extra.update(p_through=float(self.p_through), p_unknown=int(self.p_unknown))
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
            **extra,
        }

