"""The exact grid methods ``astar`` and ``dijkstra`` (same optimum): the time-limited drive of the
compiled kernels (:mod:`planner.search`) and the path they found.

``astar`` is bidirectional A* with the average potential (Ikeda et al. 1994): a forward search
from the start and a backward one from the goal over the reversed moves, keyed ``g ± (h_goal −
h_start)/2``, stopping when the two next keys add up to the best path met. ``dijkstra`` is the
plain one-directional Dijkstra from the start (the reference the tests compare with).
``unidirectional_astar`` and ``bidirectional_dijkstra`` (not methods; bench/plan.py measures
them) are what their names say.
"""

from __future__ import annotations

import time
from dataclasses import dataclass

import numpy as np

from planner import buffers, search_rules, two_threads
from planner.grid import Grid
from planner.feasibility import account
from planner.methods import SearchOptions
from planner.objectives import Objective
from planner.path import PlannedPath
from planner.landmark_slot import LandmarkTable
from planner.problem import GridProblem, Queue

# Expansions per kernel call when a time limit is set: about 10-30 ms of work, so the limit is
# honoured to within that and the clock is read rarely.
BUDGET_CHUNK = 1 << 18
NO_BUDGET = 1 << 62

DIJKSTRA, ASTAR, BIDIRECTIONAL = "dijkstra", "unidirectional_astar", "astar"
BIDIRECTIONAL_DIJKSTRA = "bidirectional_dijkstra"  # not a method either: bench/plan.py measures it


def grid_search(grid: Grid, start: tuple[int, int], goal: tuple[int, int], objective: Objective,
                connectivity: int, corner_cutting: bool, mode: str = BIDIRECTIONAL,
                time_limit: float | None = None, buckets: bool = True, threads: bool | None = None,
                landmarks: LandmarkTable | None = None) -> PlannedPath:
    """Optimal path from ``start`` to ``goal`` (in-map, unblocked cells of ``grid``) by ``mode``:
    :data:`BIDIRECTIONAL` (the ``astar`` method), :data:`ASTAR` or :data:`DIJKSTRA`; with a
    ``p_stuck`` layer, its ``p_through`` (and the infeasibility check: :func:`planner.feasibility.account`).
    ``buckets``: bucket queues where they suit the costs (:meth:`GridProblem.queue`), else heaps
    (the same optimum; bench/plan.py times both). ``threads``: a bidirectional search on buckets
    runs its two sides on two threads (:mod:`planner.two_threads`) — None: where
    :func:`planner.two_threads.wanted` says it pays, True: wherever it can, False: never.
    ``landmarks`` (the grid's, under this objective and these move rules: :mod:`planner.landmarks`)
    add their bound to the A* modes' heuristic, forward only, on heaps (their reduced costs may be
    0, below any bucket width); Dijkstra ignores them."""
    path, exhausted = _search(grid, start, goal, objective, connectivity, corner_cutting, mode, time_limit, buckets,
                              threads, landmarks)

    def reachable(unconstrained: Grid) -> bool:
        return _search(unconstrained, start, goal, objective, connectivity, corner_cutting, mode, None,
                       buckets, threads, None)[0].found

    return account(grid, path, start, goal, exhausted, reachable)


def _search(grid: Grid, start: tuple[int, int], goal: tuple[int, int], objective: Objective,
            connectivity: int, corner_cutting: bool, mode: str,
            time_limit: float | None, buckets: bool, threads: bool | None,
            landmarks: LandmarkTable | None) -> tuple[PlannedPath, bool]:
    """The search of :func:`grid_search`, and whether it ran dry (no path)."""
    with two_threads.counted() as running:
        return _counted_search(grid, start, goal, objective, connectivity, corner_cutting, mode, time_limit, buckets,
                               threads, running, landmarks)


def _counted_search(grid: Grid, start: tuple[int, int], goal: tuple[int, int], objective: Objective,
                    connectivity: int, corner_cutting: bool, mode: str, time_limit: float | None, buckets: bool,
                    threads: bool | None, running: int, landmarks: LandmarkTable | None) -> tuple[PlannedPath, bool]:
    """:func:`_search`, ``running`` searches of this process in progress (this one included)."""
    method = "dijkstra" if mode == DIJKSTRA else "astar"
    began = time.perf_counter()
    problem = GridProblem(grid, objective, connectivity, corner_cutting)
    if start == goal:
        return PlannedPath(cells=np.array([start], dtype=np.int64), cost=problem.one_cell_cost(start),
                           expanded=0, seconds=time.perf_counter() - began, objective=objective.name,
                           method=method), False
    s, t = grid.index(start), grid.index(goal)
    n = grid.cell_count
    budget = BUDGET_CHUNK if time_limit is not None else NO_BUDGET
    best = np.array([np.inf, -1.0, 0.0])
    if mode == DIJKSTRA or mode == BIDIRECTIONAL_DIJKSTRA:
        landmarks = None
    # with landmarks, A* runs forward only: their bound in the average potential of the
    # bidirectional search expanded about as many cells and measured slower (docs/planner.md)
    if mode in (BIDIRECTIONAL, BIDIRECTIONAL_DIJKSTRA) and landmarks is None:
        kernel_mode, wt, wo = search_rules.BOTH, 0.5, 0.5
    else:
        kernel_mode, wt, wo = search_rules.FORWARD, 1.0, 0.0
    reach = max(abs(start[0] - goal[0]), abs(start[1] - goal[1]))
    queue = problem.queue(mode in (BIDIRECTIONAL, ASTAR), buckets, reach) if landmarks is None \
        else Queue(problem.heuristic_scale)
    both = kernel_mode == search_rules.BOTH and queue.delta > 0.0 and not problem.virtual_start
    with buffers.borrowed(n * (2 if kernel_mode == search_rules.BOTH else 1)) as state:
        if both and (threads if threads is not None else two_threads.wanted(reach, running)):
            cells, status, expanded, best = two_threads.search_both(
                problem, state, s, t, queue, budget, None if time_limit is None else began + time_limit)
            elapsed = time.perf_counter() - began
        else:
            first = True
            while True:
                cells = problem.drive(state, kernel_mode, s, t, first, best, budget, queue, wt, wo, landmarks)
                first = False
                elapsed = time.perf_counter() - began
                status = int(state.info[0, search_rules.STATUS])
                expanded = int(state.info[0, search_rules.EXPANDED] + state.info[1, search_rules.EXPANDED])
                if status != search_rules.RUNNING or (time_limit is not None and elapsed >= time_limit):
                    break
    if status == search_rules.RUNNING:
        return PlannedPath.not_found(f"time limit of {time_limit:g} s reached after {expanded} expansions",
                                     expanded=expanded, seconds=elapsed, objective=objective.name,
                                     method=method), False
    if status == search_rules.EXHAUSTED:
        return PlannedPath.not_found(f"no path: the goal {goal} is not reachable from the start {start} "
                                     f"({connectivity}-connected, corner cutting "
                                     f"{'allowed' if corner_cutting else 'forbidden'})",
                                     expanded=expanded, seconds=elapsed, objective=objective.name,
                                     method=method), True
    return PlannedPath(cells=cells, cost=float(best[0]), expanded=expanded,
                       seconds=time.perf_counter() - began, objective=objective.name, method=method), False


@dataclass(frozen=True)
class GridMethod:
    """One exact grid search (``mode``) on the 4- or 8-connected grid; plans oriented costmaps."""

    name: str
    mode: str
    default_objective: str = "cell_sum"
    oriented: bool = True
    continuous: bool = False

    def search(self, grid: Grid, start: tuple[int, int], goal: tuple[int, int],
               objective: Objective, options: SearchOptions) -> PlannedPath:
        # a kept grid's landmarks (planner.landmarks), once its second plan has built them
        landmarks = (None if self.mode == DIJKSTRA
                     else grid.landmarks.for_plan(grid, objective, options.connectivity, options.corner_cutting))
        return grid_search(grid, start, goal, objective, options.connectivity, options.corner_cutting,
                           self.mode, options.time_limit, landmarks=landmarks)


METHODS = (GridMethod("astar", BIDIRECTIONAL), GridMethod("dijkstra", DIJKSTRA))
