"""The two path objectives on a grid, their admissible A* heuristics, and path evaluation.

``cell_sum`` (SPEC Eq. 2): the cost of a path is the sum of the costs of every cell it visits,
start and goal included; a diagonal step costs its target cell like an axial one. This is what
scikit-image's ``MCP`` accumulates (its cumulative cost at the start cell is the start cell's
cost, so its value at the goal equals ours exactly).

``cost_distance``: a step from cell u to cell v costs ``length · (c[u] + c[v]) / 2`` with
length 1 (axial) or √2 (diagonal) cells — the integral of the piecewise-constant cost along
the segment between the two cell centres. This is ``MCP_Geometric``'s metric (its cumulative
cost at the start is 0). With unit costs it is the path length in cells.

Heuristics (``c_min`` = cheapest passable cell): every step costs at least ``c_min`` times its
length (cost_distance) or ``c_min`` (cell_sum), so ``c_min`` × the octile, Chebyshev or
Manhattan distance to the goal never overestimates and is consistent.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from planner import search
from planner.errors import PlanningError

OBJECTIVES = ("cell_sum", "cost_distance")


@dataclass(frozen=True)
class Objective:
    name: str
    geometric: bool

    def heuristic_kind(self, connectivity: int) -> int:
        """Distance the A* heuristic scales: 4-connected → Manhattan; 8 → octile or Chebyshev."""
        if connectivity == 4:
            return search.MANHATTAN
        return search.OCTILE if self.geometric else search.CHEBYSHEV


def get_objective(name: str) -> Objective:
    if name not in OBJECTIVES:
        raise PlanningError(f"unknown objective {name!r}; choose one of {', '.join(OBJECTIVES)}")
    return Objective(name=name, geometric=name == "cost_distance")


def path_cost(costmap: np.ndarray, cells: np.ndarray, objective: str) -> float:
    """Cost of a grid path ``cells`` [K, 2] (row, col) under ``objective`` (no validity check).

    Steps must join 4- or 8-neighbours (for cost_distance the step length is √(dr² + dc²)).
    """
    cells = np.asarray(cells, dtype=np.int64)
    values = np.asarray(costmap, dtype=np.float64)[cells[:, 0], cells[:, 1]]
    if not get_objective(objective).geometric:
        return float(values.sum())
    lengths = np.hypot(*np.diff(cells, axis=0).T)
    return float(np.sum(lengths * 0.5 * (values[:-1] + values[1:])))
