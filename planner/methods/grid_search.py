"""The exact grid methods ``astar`` and ``dijkstra`` (same optimum; A* expands fewer nodes): the
time-limited drive of the compiled kernel (:mod:`planner.search`) and the path it found."""

from __future__ import annotations

import time
from dataclasses import dataclass

import numpy as np

from planner import search
from planner.grid import Grid
from planner.objectives import Objective
from planner.methods import SearchOptions
from planner.path import PlannedPath

# Expansions per kernel call when a time limit is set: about 10-30 ms of work, so the limit is
# honoured to within that and the clock is read rarely.
BUDGET_CHUNK = 1 << 18

# The heuristic is shrunk by this factor so that float rounding in the accumulated costs can
# never make it exceed the true cost-to-go (it stays admissible and consistent in floats).
HEURISTIC_SAFETY = 1.0 - 1e-12


def grid_search(grid: Grid, start: tuple[int, int], goal: tuple[int, int], objective: Objective,
                connectivity: int, corner_cutting: bool, astar: bool,
                time_limit: float | None) -> PlannedPath:
    """Optimal path from ``start`` to ``goal`` on ``grid``; both are in-map, unblocked cells."""
    method = "astar" if astar else "dijkstra"
    began = time.perf_counter()
    n = grid.cost.size // grid.stride
    s, g = grid.index(start), grid.index(goal)
    oriented = grid.headings is not None
    # cell_sum counts the start cell: unoriented at once, oriented on the first move (its bin)
    start_term = oriented and not objective.geometric
    dist = np.full(n, np.inf)
    dist[s] = 0.0 if objective.geometric or oriented else grid.cost[s]
    step_in = np.empty(n, dtype=np.int8)
    pos = np.empty(n, dtype=np.int32)
    heap_node = np.empty(n, dtype=np.int32)
    heap_key = np.empty(n, dtype=np.float64)
    state = np.zeros(3, dtype=np.int64)
    h_scale = grid.min_cost * HEURISTIC_SAFETY if astar else 0.0
    h_kind = objective.heuristic_kind(connectivity)
    budget = BUDGET_CHUNK if time_limit is not None else np.iinfo(np.int64).max
    while True:
        search.best_first(grid.cost, grid.width, s, g, connectivity, corner_cutting,
                          objective.geometric, h_kind, h_scale, dist, step_in, pos, heap_node,
                          heap_key, state, budget, oriented, start_term)
        elapsed = time.perf_counter() - began
        if state[search.STATUS] != search.RUNNING:
            break
        if elapsed >= time_limit:
            return PlannedPath.not_found(f"time limit of {time_limit:g} s reached after "
                                  f"{int(state[search.EXPANDED])} expansions",
                                  expanded=int(state[search.EXPANDED]), seconds=elapsed,
                                  objective=objective.name, method=method)
    if state[search.STATUS] == search.EXHAUSTED:
        return PlannedPath.not_found(f"no path: the goal {goal} is not reachable from the start {start} "
                              f"({connectivity}-connected, corner cutting "
                              f"{'allowed' if corner_cutting else 'forbidden'})",
                              expanded=int(state[search.EXPANDED]), seconds=elapsed,
                              objective=objective.name, method=method)
    cells = grid.cells(search.trace(step_in, grid.width, s, g))
    cost = float(dist[g]) if s != g or objective.geometric else grid.standing_cost(start)
    return PlannedPath(cells=cells, cost=cost, expanded=int(state[search.EXPANDED]),
                seconds=elapsed, objective=objective.name, method=method)



@dataclass(frozen=True)
class GridMethod:
    """Dijkstra (``astar=False``) or A* on the 4- or 8-connected grid; plans oriented costmaps."""

    name: str
    astar: bool
    default_objective: str = "cell_sum"
    oriented: bool = True
    continuous: bool = False

    def search(self, grid: Grid, start: tuple[int, int], goal: tuple[int, int],
               objective: Objective, options: SearchOptions) -> PlannedPath:
        return grid_search(grid, start, goal, objective, options.connectivity, options.corner_cutting,
                           astar=self.astar, time_limit=options.time_limit)


METHODS = (GridMethod("astar", astar=True), GridMethod("dijkstra", astar=False))
