"""Answers cached by goal: a goal's cost-to-go field, from which any start's optimal path is a
walk down the field.

A :class:`CostToGo` is a Dijkstra from the goal over the reversed moves (:mod:`planner.search`,
``BACKWARD``): the cost to go of a cell is the optimal cost of a path from it to the goal under
the same objective and rules as :func:`planner.plan` (oriented costmaps too), and each cell
keeps the move that starts its optimal path. The search is *lazy*: it runs only as far as the
starts asked so far need — a start is answered once the search has expanded it (or, oriented
``cell_sum``, once no first move could still improve it) — and resumes for a start it has not
reached. Answering an already reached start is a walk of the path's length.

:class:`FieldCache` keeps fields by (costmap key, goal, objective, options) in a bounded LRU by
bytes; the caller supplies the costmap's key (an id, a version, or :func:`costmap_digest`), which
must change whenever the costmap or its ``sigma`` / ``p_stuck`` layers do. :func:`plan_to_goal`
plans several starts to one goal, through a cache when given one.
"""

from __future__ import annotations

import hashlib
import threading
import time
from collections import OrderedDict
from collections.abc import Hashable, Sequence
from dataclasses import replace
from typing import Callable

import numpy as np

from planner import field_walk, search_rules
from planner.buffers import SearchState
from planner.feasibility import account
from planner.grid import Grid, as_cell, endpoints, prepare
from planner.methods.grid_search import BUDGET_CHUNK, NO_BUDGET, grid_search
from planner.objectives import Objective, get_objective
from planner.path import PlannedPath
from planner.problem import GridProblem

# Bytes of fields a cache keeps by default: a 1024² field takes 8.6 MB while it is being
# computed and 9.4 MB once complete.
DEFAULT_CACHE_BYTES = 512 * 2**20


class CostToGo:
    """The cost-to-go field of ``goal`` on ``grid`` under ``objective``, ``connectivity`` and
    ``corner_cutting`` (exact: the same optimum as a search from each start). Thread-safe: one
    query extends the field at a time."""

    def __init__(self, grid: Grid, goal: tuple[int, int], objective: Objective, connectivity: int,
                 corner_cutting: bool):
        self.problem = GridProblem(grid, objective, connectivity, corner_cutting)
        self.goal = goal
        self._goal_index = grid.index(goal)
        self._state: SearchState | None = SearchState(grid.cell_count)
        self._state.begin()
        self._opened = False
        self._queue = self.problem.queue(heuristic=False)  # every resumed call of the search uses it
        self._lock = threading.Lock()
        # once the search has run dry: the final costs to go (inf where unreachable) and moves
        self._costs: np.ndarray | None = None
        self._steps: np.ndarray | None = None
        self._expanded_total = 0

    @property
    def complete(self) -> bool:
        """Whether the search has reached every cell that can reach the goal."""
        return self._costs is not None

    @property
    def nbytes(self) -> int:
        state = self._state  # read once: a cache's trim asks without this field's lock, as a query finishes it
        if state is not None:
            return state.nbytes
        assert self._costs is not None and self._steps is not None
        return self._costs.nbytes + self._steps.nbytes

    def costs(self) -> np.ndarray:
        """``[H, W]`` float64: every cell's cost to go *excluding its own start term* — the
        cost of the moves of its optimal path; inf where the goal is unreachable or the cell is
        blocked — completing the field first. (A plan from a cell adds its start term: its own
        cost under unoriented cell_sum; oriented cell_sum charges the start in the first move's
        bin, :meth:`plan`.)"""
        with self._lock:
            while not self.complete:
                self._extend(-1, NO_BUDGET, np.array([np.inf, -1.0, 0.0]))
            assert self._costs is not None
            grid = self.problem.grid
            return np.where(grid.blocked_mask(), np.inf, self._costs.reshape(grid.shape))

    def plan(self, start: tuple[int, int], *, time_limit: float | None = None, cached: bool = False) -> PlannedPath:
        """The optimal path from ``start`` (an in-map, unblocked cell) to the goal, walked down
        the field, extending it first as far as ``start`` needs (within ``time_limit`` s; the
        path is not found if that runs out). ``cost_to_go`` of the result is ``"cached"`` when
        ``cached`` (the caller found this field in a cache), else ``"computed"``; ``method`` is
        ``"dijkstra"`` (the field's search). With a ``p_stuck`` layer: ``p_through``, and a
        :class:`PlanningError` for a pair infeasible under ``p_max`` (:func:`planner.feasibility.account`)."""
        path, exhausted = self._answer(start, time_limit, cached)
        problem = self.problem
        grid = problem.grid

        def reachable(unconstrained: Grid) -> bool:
            return grid_search(unconstrained, start, self.goal, problem.objective, problem.connectivity,
                               problem.corner_cutting).found

        return account(grid, path, start, self.goal, exhausted, reachable)

    def _answer(self, start: tuple[int, int], time_limit: float | None, cached: bool) -> tuple[PlannedPath, bool]:
        """:meth:`plan`'s path, and whether the field has no path from ``start`` at all."""
        method = "dijkstra"
        began = time.perf_counter()
        problem = self.problem
        objective = problem.objective.name
        source = "cached" if cached else "computed"
        if start == self.goal:
            return PlannedPath(cells=np.array([start], dtype=np.int64), cost=problem.one_cell_cost(start),
                               expanded=0, seconds=time.perf_counter() - began, objective=objective,
                               method=method, cost_to_go=source), False
        s = problem.grid.index(start)
        budget = BUDGET_CHUNK if time_limit is not None else NO_BUDGET
        best = np.array([np.inf, -1.0, 0.0])
        with self._lock:
            expanded_before = self.expanded
            while True:
                if self.complete:
                    cells, status = self._walk(s, best)
                else:
                    cells, status = self._extend(s, budget, best)
                elapsed = time.perf_counter() - began
                expanded = self.expanded - expanded_before
                if status != search_rules.RUNNING:
                    break
                if time_limit is not None and elapsed >= time_limit:
                    return PlannedPath.not_found(f"time limit of {time_limit:g} s reached after {expanded} "
                                                 "expansions of the goal's cost-to-go field", expanded=expanded,
                                                 seconds=elapsed, objective=objective, method=method), False
        if status != search_rules.FOUND:
            return replace(PlannedPath.not_found(
                f"no path: the goal {self.goal} is not reachable from the start {start} "
                f"({problem.connectivity}-connected, corner cutting "
                f"{'allowed' if problem.corner_cutting else 'forbidden'})",
                expanded=expanded, seconds=elapsed, objective=objective, method=method), cost_to_go=source), True
        return PlannedPath(cells=cells, cost=float(best[0]), expanded=expanded, seconds=time.perf_counter() - began,
                           objective=objective, method=method, cost_to_go=source), False

    @property
    def expanded(self) -> int:
        """Cells the field's search has expanded so far."""
        if self._state is None:
            return self._expanded_total
        return int(self._state.info[0, search_rules.EXPANDED])

    def _extend(self, start: int, budget: int, best: np.ndarray) -> tuple[np.ndarray, int]:
        """Resume the search for ``start`` (-1: to the end); its cells and status (FOUND,
        EXHAUSTED: none, RUNNING: budget spent)."""
        state = self._state
        assert state is not None
        problem = self.problem
        cells = problem.drive(state, search_rules.BACKWARD, start, self._goal_index, not self._opened, best, budget,
                              self._queue)
        self._opened = True
        status = int(state.info[0, search_rules.STATUS])
        if state.info[0, search_rules.SIZE] == 0:
            self._finish()
        return cells, status

    def _finish(self) -> None:
        """The search ran dry: keep only the final costs and moves (9 bytes a cell)."""
        state = self._state
        assert state is not None
        records = state.records
        reached = ((records & search_rules.MARK) >> search_rules.GEN_SHIFT) == state.gen
        self._costs = np.where(reached, (records & search_rules.LABEL).view(np.float64), np.inf)
        self._steps = (records & search_rules.CODE).astype(np.uint8)
        self._expanded_total = int(state.info[0, search_rules.EXPANDED])
        self._state = None

    def _walk(self, start: int, best: np.ndarray) -> tuple[np.ndarray, int]:
        """The path from ``start`` down a complete field."""
        assert self._costs is not None and self._steps is not None
        problem = self.problem
        grid = problem.grid
        cells = field_walk.walk(grid.cost, grid.stride, grid.shape[0], grid.shape[1], problem.connectivity,
                            problem.corner_cutting, grid.unknown_cost, grid.lethal, self._costs, self._steps,
                            start, self._goal_index, problem.start_term(start), problem.virtual_start, best)
        return cells, (search_rules.FOUND if best[0] < np.inf else search_rules.EXHAUSTED)


def costmap_digest(*arrays: np.ndarray | None) -> str:
    """A content key for :class:`FieldCache`: a BLAKE2b digest of the arrays' shapes, dtypes and
    bytes (None entries included as such), e.g. ``costmap_digest(costmap, sigma, p_stuck)``.
    One read of the arrays (about 1 ms per 1024² float32 layer)."""
    digest = hashlib.blake2b(digest_size=16)
    for array in arrays:
        if array is None:
            digest.update(b"none")
            continue
        array = np.ascontiguousarray(array)
        digest.update(f"{array.dtype.str}{array.shape}".encode())
        digest.update(array.reshape(-1).view(np.uint8).data)
    return digest.hexdigest()


# Goals a cache remembers having been asked for (:meth:`FieldCache.wanted`), beyond its fields.
REMEMBERED_GOALS = 4096


class FieldCache:
    """Cost-to-go fields by key, least recently used dropped first once they hold more than
    ``max_bytes`` (a field larger than that is computed but not kept). Thread-safe."""

    def __init__(self, max_bytes: int = DEFAULT_CACHE_BYTES):
        self.max_bytes = int(max_bytes)
        self._fields: OrderedDict[Hashable, CostToGo] = OrderedDict()
        self._asked: OrderedDict[Hashable, None] = OrderedDict()
        self._lock = threading.Lock()
        self.hits = 0
        self.misses = 0

    def wanted(self, key: Hashable) -> bool:
        """Whether a field under ``key`` (:func:`goal_key`) is worth using: it is cached, or its
        goal was asked for before (the last :data:`REMEMBERED_GOALS` asked). A first plan to a
        goal is cheaper as a search (a lazy field expands all that is closer to the goal than the
        start: about 4 × A*'s work, measured on 512² maps); from the second on the field pays."""
        with self._lock:
            if key in self._fields or key in self._asked:
                return True
            self._asked[key] = None
            if len(self._asked) > REMEMBERED_GOALS:
                self._asked.popitem(last=False)
            return False

    def __len__(self) -> int:
        return len(self._fields)

    @property
    def nbytes(self) -> int:
        with self._lock:
            return sum(field.nbytes for field in self._fields.values())

    def get(self, key: Hashable, make: Callable[[], CostToGo]) -> tuple[CostToGo, bool]:
        """The field under ``key`` and True, or a new one from ``make()`` (kept) and False."""
        with self._lock:
            field = self._fields.get(key)
            if field is not None:
                self._fields.move_to_end(key)
                self.hits += 1
                return field, True
            self.misses += 1
        field = make()
        with self._lock:
            self._fields[key] = self._fields.get(key, field)
            self._fields.move_to_end(key)
            return self._fields[key], False

    def trim(self) -> None:
        """Drop least recently used fields until the cache holds at most ``max_bytes`` (fields
        grow while they are extended, so this runs after each use)."""
        with self._lock:
            total = sum(field.nbytes for field in self._fields.values())
            while self._fields and total > self.max_bytes:
                _, dropped = self._fields.popitem(last=False)
                total -= dropped.nbytes

    def clear(self) -> None:
        with self._lock:
            self._fields.clear()


def goal_key(costmap_key: Hashable, shape: tuple[int, ...], goal: tuple[int, int], objective: str,
             connectivity: int, corner_cutting: bool, unknown_cost: float | None, lethal: float | None,
             risk: float, p_max: float | None, failure_cost: float | None) -> tuple:
    """The :class:`FieldCache` key of a goal's field: the costmap's key and shape, the goal and
    every option the field depends on, as given (a hit skips preparing the costmap — the key
    stands for it and its layers —, and options that do not prepare are never stored)."""
    return (costmap_key, tuple(shape), tuple(goal), objective, connectivity, bool(corner_cutting), unknown_cost,
            lethal, risk, p_max, failure_cost)


def plan_to_goal(costmap: np.ndarray, starts: Sequence[tuple[int, int]], goal: tuple[int, int], *,
                 objective: str | None = None, connectivity: int = 8, corner_cutting: bool = True,
                 unknown_cost: float | None = None, lethal: float | None = None, sigma: np.ndarray | None = None,
                 risk: float = 0.0, p_stuck: np.ndarray | None = None, p_max: float | None = None,
                 failure_cost: float | None = None, time_limit: float | None = None,
                 cache: FieldCache | None = None, costmap_key: Hashable | None = None) -> list[PlannedPath]:
    """Optimal paths from each of ``starts`` to ``goal`` — :func:`planner.plan`'s grid semantics
    and options (the exact grid methods' optimum; ``time_limit`` s for all starts together) —
    walked down the goal's cost-to-go field: computed once for all the starts, or taken from
    ``cache`` under ``costmap_key`` (both or neither; the key identifies the costmap and its
    ``sigma`` / ``p_stuck`` layers) and extended there only as far as new starts need.

    Each result says ``cost_to_go`` ``"cached"`` or ``"computed"``. Bad input, a start or goal
    off the map or blocked, and a pair infeasible under ``p_max`` are :class:`PlanningError`s,
    as for :func:`planner.plan`."""
    from planner.errors import PlanningError

    if (cache is None) != (costmap_key is None):
        raise PlanningError("a field cache needs the costmap's key (costmap_key), and a key a cache")
    if connectivity not in (4, 8):
        raise PlanningError(f"connectivity must be 4 or 8, got {connectivity!r}")
    if time_limit is not None and not (isinstance(time_limit, (int, float)) and 0 < time_limit < float("inf")):
        raise PlanningError(f"time_limit must be positive and finite, got {time_limit!r}")
    spec = get_objective("cell_sum" if objective is None else objective)
    corner_cutting = bool(corner_cutting)

    def make() -> CostToGo:
        grid = prepare(costmap, unknown_cost=unknown_cost, lethal=lethal, sigma=sigma, risk=risk, p_stuck=p_stuck,
                       p_max=p_max, failure_cost=failure_cost)
        return CostToGo(grid, as_cell("goal", goal, grid.shape), spec, connectivity, corner_cutting)

    if cache is not None:
        key = goal_key(costmap_key, np.shape(costmap), goal, spec.name, connectivity, corner_cutting, unknown_cost,
                       lethal, risk, p_max, failure_cost)
        field, cached = cache.get(key, make)
    else:
        field, cached = make(), False
    cells = [endpoints(field.problem.grid, start, field.goal)[0] for start in starts]
    deadline = None if time_limit is None else time.perf_counter() + float(time_limit)
    results = []
    try:
        for start in cells:
            left = None if deadline is None else max(deadline - time.perf_counter(), 1e-9)
            results.append(field.plan(start, time_limit=left, cached=cached))
    finally:
        if cache is not None:
            cache.trim()
    return results
