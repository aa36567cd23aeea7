"""The two path objectives on a grid, their admissible A* heuristics, and path evaluation.

``cell_sum`` (SPEC Eq. 2): the cost of a path is the sum of the costs of every cell it visits,
start and goal included; a diagonal step costs its target cell like an axial one. This is what
scikit-image's ``MCP`` accumulates (its cumulative cost at the start cell is the start cell's
cost, so its value at the goal equals ours exactly).

``cost_distance``: a step from cell u to cell v costs ``length · (c[u] + c[v]) / 2`` with
length 1 (axial) or √2 (diagonal) cells — the integral of the piecewise-constant cost along
the segment between the two cell centres. This is ``MCP_Geometric``'s metric (its cumulative
cost at the start is 0). With unit costs it is the path length in cells.

On an oriented costmap ``[K, H, W]`` a step reads its cells in the heading bin of its direction
(``planner.headings``): ``c_k`` below. ``cell_sum`` charges each cell in the bin of the step that
enters it and the start cell in the bin of the first step, ``c_k1(p_0) + Σ_i c_ki(p_i)``;
``cost_distance`` charges both halves of a step in its bin, ``ℓ · (c_k[u] + c_k[v]) / 2``. Both
are sums of per-step terms (the start's steps carry the start cell), so the search needs no
(cell, heading) states.

Heuristics (``c_min`` = cheapest passable cell, or direction entry): every step costs at least ``c_min`` times its
length (cost_distance) or ``c_min`` (cell_sum), so ``c_min`` × the octile, Chebyshev or
Manhattan distance to the goal never overestimates and is consistent.

This module is numpy-only (:meth:`Objective.heuristic_kind` imports the compiled search), so
``terrex plan`` takes its ``--objective`` choices, :data:`OBJECTIVES`, from here without loading numba.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from planner.errors import PlanningError
from planner.headings import move_bins, move_index

OBJECTIVES = ("cell_sum", "cost_distance")


@dataclass(frozen=True)
class Objective:
    name: str
    geometric: bool

    def heuristic_kind(self, connectivity: int) -> int:
        """Distance the A* heuristic scales: 4-connected → Manhattan; 8 → octile or Chebyshev."""
        from planner import search_rules  # numba: here, not at module level (see the module docstring)

        if connectivity == 4:
            return search_rules.MANHATTAN
        return search_rules.OCTILE if self.geometric else search_rules.CHEBYSHEV


_BY_NAME = {name: Objective(name=name, geometric=name == "cost_distance") for name in OBJECTIVES}


def get_objective(name: str) -> Objective:
    if not isinstance(name, str) or name not in _BY_NAME:
        raise PlanningError(f"unknown objective {name!r}; choose one of {', '.join(OBJECTIVES)}")
    return _BY_NAME[name]


def visited_costs(costmap: np.ndarray, cells: np.ndarray) -> np.ndarray:
    """float64 ``[N]``: the cost ``cell_sum`` charges each cell of the grid path ``cells``
    [N, 2] — its value, or on an oriented costmap [K, H, W] its value in the bin of the step
    entering it (the start: of the first step; a one-cell path: its cheapest bin)."""
    cells = np.asarray(cells, dtype=np.int64).reshape(-1, 2)
    costmap = np.asarray(costmap)  # read where the path goes, converted there: no copy of the whole map
    if costmap.ndim == 2:
        return costmap[cells[:, 0], cells[:, 1]].astype(np.float64)
    if len(cells) == 1:
        return costmap[:, cells[0, 0], cells[0, 1]].astype(np.float64).min(keepdims=True)
    entered, left = _step_costs(costmap, cells)
    return np.concatenate([left[:1], entered])


def _step_costs(costmap: np.ndarray, cells: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Per step of an oriented path: the costs of the cell it enters and of the cell it leaves,
    both in the step's heading bin (the mean of two bins at a tie)."""
    steps = np.diff(cells, axis=0)
    bins_a, bins_b = move_bins(costmap.shape[0])
    move = move_index(steps[:, 0], steps[:, 1])

    def at(points: np.ndarray) -> np.ndarray:
        return 0.5 * (costmap[bins_a[move], points[:, 0], points[:, 1]].astype(np.float64)
                      + costmap[bins_b[move], points[:, 0], points[:, 1]].astype(np.float64))

    return at(cells[1:]), at(cells[:-1])


def path_cost(costmap: np.ndarray, cells: np.ndarray, objective: str) -> float:
    """Cost of a grid path ``cells`` [N, 2] (row, col) under ``objective`` on ``costmap``
    [H, W] or oriented [K, H, W] (no validity check: NaN and inf entries count as they are).

    Steps must join 4- or 8-neighbours (for cost_distance the step length is √(dr² + dc²)). A
    one-cell path costs its cell (oriented: its cheapest bin) under cell_sum, 0 under
    cost_distance.
    """
    cells = np.asarray(cells, dtype=np.int64).reshape(-1, 2)
    costmap = np.asarray(costmap, dtype=np.float64)
    if not get_objective(objective).geometric:
        return float(visited_costs(costmap, cells).sum())
    lengths = np.hypot(*np.diff(cells, axis=0).T)
    if costmap.ndim == 2:
        values = costmap[cells[:, 0], cells[:, 1]]
        return float(np.sum(lengths * 0.5 * (values[:-1] + values[1:])))
    if len(cells) == 1:
        return 0.0
    entered, left = _step_costs(costmap, cells)
    return float(np.sum(lengths * 0.5 * (left + entered)))
