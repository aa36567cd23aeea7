"""Continuous planning with OMPL's asymptotically optimal planners over a costmap.

The state space is the plane in cell coordinates (row, col), bounded by the map's outer edges
(``RealVectorStateSpace(2)``, ``[-0.5, H - 0.5] × [-0.5, W - 0.5]``). Everything is measured
with :mod:`planner.traversal`'s exact metric — the integral of the piecewise-constant costmap
along each straight motion — so the cost of an OMPL path and of a grid ``cost_distance`` path
are directly comparable. A motion is valid only if it touches no blocked cell, corners and
edges included; a state only if no blocked cell's closed square contains it.

On an oriented costmap ``[K, H, W]`` a straight motion runs in one heading, its direction, so
its cost is the integral over that heading's bin (and it is blocked where that bin is); a state
is free where some bin is. The robot turns in place at a vertex for nothing, as a grid path
does between moves, so the plane needs no heading coordinate: the cost of a path is a sum over
its motions of what each costs on its own.

Quirks of the ``ompl`` 2.0.1 wheel this module works around (measured):

- a Python objective must subclass ``ob.OptimizationObjective`` and override ``motionCost``,
  ``stateCost`` and ``motionCostHeuristic`` (``StateCostIntegralObjective.stateCost``
  overrides are silently ignored); ``setCostToGoHeuristic`` rejects Python callables, so
  informed samplers have no cost-to-go heuristic;
- PRM / PRM* hang with a Python objective and AORRTC crashes (segfault), so they are not
  offered;
- ``SimpleSetup`` with Python validators leaks its objects at exit (nanobind prints warnings),
  and so do a motion validator built on the SpaceInformation it validates for and a call of
  BIT*'s ``getPlannerData``: we use a bare ``SpaceInformation`` + ``ProblemDefinition`` +
  planner, the validator on a separate SpaceInformation, and count work ourselves;
- ``ou.RNG.setSeed`` only takes effect before OMPL's first random draw in the process: the
  first OMPL plan that passes a seed seeds the process; later seeds are reported as not applied.
  Even with a seed, a time-limited anytime planner is reproducible only as far as the number
  of iterations that fit in the time limit is.
"""

from __future__ import annotations

import functools
import math
import threading
import time
from dataclasses import dataclass, replace

import numpy as np

from planner.errors import PlanningError
from planner.grid import Grid
from planner.methods import SearchOptions
from planner.methods.grid_search import grid_search
from planner.objectives import Objective
from planner.path import PlannedPath
from planner.traversal import (crossed_values, oriented_polyline_cost, oriented_segment_cost, point_free,
                               polyline_cells)

# method suffix → OMPL geometric planner class (asymptotically optimal ones, plus RRTConnect
# for a fast first feasible path)
PLANNERS = {
    "bitstar": "BITstar",
    "rrtstar": "RRTstar",
    "informedrrtstar": "InformedRRTstar",
    "sorrtstar": "SORRTstar",
    "fmt": "FMT",
    "rrtconnect": "RRTConnect",
}

DEFAULT_TIME_LIMIT = 1.0  # seconds, when a request sets none

# Planners refused on oriented costmaps (OmplMethod.oriented): BIT* did not return from its solve
# on an asymmetric one (measured, see docs/planner.md).
UNORIENTED = frozenset({"bitstar"})

# Planners given the objective in units of the cheapest cell (C++ heuristics and informed
# sampling); BIT* (and SORRT*, FMT*: measured) keep a Python heuristic — with the path-length
# objective BIT* found no path at all in the ompl 2.0.1 wheel. Only where a motion costs the
# same both ways: RRT* and its kin reuse a motion's cost for its reverse when the objective
# says it is symmetric, and the path-length objective's isSymmetric cannot be overridden from
# Python (the generic one's can), so on an oriented costmap whose opposite headings differ they
# take the generic objective (with the path-length one they stopped within 0.05 s at paths
# 3-6 × the optimum of a one-way map, their trees believing the reverse costs; measured).
LENGTH_UNITS = frozenset({"rrtstar", "informedrrtstar"})

# The planners stop once their path costs at most this times the grid optimum. Not 1 exactly:
# where the grid optimum is itself a straight line (an axis or a diagonal over uniform cost) no
# polyline beats it, and its sampled line integral lands ~1e-5 above the grid's sum, so a strict
# threshold would always run to the time limit.
STOP_AT = 1.0 + 1e-3

_seed_lock = threading.Lock()
_process_seed: dict[str, int | None] = {"seed": None, "used": False}


def _apply_seed(seed: int | None) -> str:
    """Seed OMPL's process-wide RNG if still possible; returns a note when a seed is not applied."""
    from ompl import util as ou

    with _seed_lock:
        note = ""
        if seed is not None:
            if not _process_seed["used"]:
                ou.RNG.setSeed(int(seed))
                _process_seed["seed"] = int(seed)
            elif _process_seed["seed"] != int(seed):
                note = (f"seed {seed} not applied: OMPL's random generator was already in use in this "
                        f"process (seeded with {_process_seed['seed']}); seeds take effect only on the "
                        f"first OMPL plan of a process")
        _process_seed["used"] = True
        return note


@functools.cache
def _classes():
    """The OMPL subclasses, defined on first use so that importing the planner does not load OMPL."""
    from ompl import base as ob

    class CostmapMotionValidator(ob.MotionValidator):
        """Exact: a motion is valid iff its segment touches no blocked cell."""

        def __init__(self, si, metric):
            super().__init__(si)
            self.metric = metric

        def checkMotion(self, s1, s2, *last_valid):
            return math.isfinite(self.metric.segment(s1, s2))

    class CostmapObjective(ob.OptimizationObjective):
        """Integral of the costmap along motions (cost_distance metric, cell units), with the
        admissible heuristic ``c_min`` × Euclidean length (a Python call each)."""

        def __init__(self, si, metric):
            super().__init__(si)
            self.metric = metric

        def stateCost(self, s):
            return ob.Cost(0.0)

        def isSymmetric(self):
            # RRT* and its kin reuse a motion's cost for its reverse when this is True
            return self.metric.symmetric

        def motionCost(self, s1, s2):
            return ob.Cost(self.metric.segment(s1, s2))

        def motionCostHeuristic(self, s1, s2):
            return ob.Cost(self.metric.min_cost * math.hypot(s1[0] - s2[0], s1[1] - s2[1]))

    class LengthUnitsObjective(ob.PathLengthOptimizationObjective):
        """The same integral in units of the cheapest cell cost: then no motion costs less than
        its length, so the path-length objective's own heuristics (C++: Euclidean distance, the
        informed samplers' ellipse) stay admissible and cost no Python call; only
        ``motionCost`` is ours."""

        def __init__(self, si, metric):
            super().__init__(si)
            self.metric = metric

        def motionCost(self, s1, s2):
            return ob.Cost(self.metric.segment(s1, s2) / self.metric.min_cost)

    return CostmapMotionValidator, {False: CostmapObjective, True: LengthUnitsObjective}




class _Metric:
    """Segment costs on one costmap, with the last result remembered: planners check a motion
    and then ask its cost, so each segment is traversed once. An oriented costmap's segment is
    integrated over the bin of its heading (:func:`planner.traversal.oriented_segment_cost`);
    an unoriented one is the single bin."""

    def __init__(self, grid: Grid):
        self.layers = grid.padded_layers()
        # a point is free where the robot may stand in some heading: each cell's cheapest bin
        self.standing = self.layers.min(axis=0) if len(self.layers) > 1 else self.layers[0]
        # the cheapest entry of any bin (not only the 8 grid moves' bins: a segment may run in
        # any heading), so that no segment costs less than min_cost per cell of length
        self.min_cost = float(self.standing.min())
        # a motion costs the same both ways only when opposite headings read equal costs (LENGTH_UNITS)
        headings = len(self.layers)
        self.symmetric = bool(np.all(self.layers == self.layers[:1])) or (
            headings % 2 == 0 and np.array_equal(self.layers, np.roll(self.layers, headings // 2, axis=0)))
        self._last_key: tuple = ()
        self._last_value = 0.0
        self.segments = 0  # segments traversed: the planner's work, reported as PlannedPath.expanded

    def segment(self, s1, s2) -> float:
        key = (s1[0], s1[1], s2[0], s2[1])
        if key != self._last_key:
            self.segments += 1
            self._last_value = oriented_segment_cost(self.layers, *key)
            self._last_key = key
        return self._last_value

    def valid(self, s) -> bool:
        return point_free(self.standing, s[0], s[1])


def _with_p_through(grid: Grid, path: PlannedPath) -> PlannedPath:
    """``path`` with its probability of getting through when ``grid`` has a ``p_stuck`` rule:
    Π (1 − P) over the cells its polyline crosses, each read in the heading bin of the segment
    crossing it (docs/planner.md); unknown P left out and counted."""
    rule = grid.failure
    if rule is None:
        return path
    p = crossed_values(rule.p_stuck.reshape(-1, *grid.shape), path.points)
    known = ~np.isnan(p)
    return replace(path, p_through=float(np.prod(1.0 - p[known])), p_unknown=int((~known).sum()))


def ompl_search(grid: Grid, start: tuple[int, int], goal: tuple[int, int], name: str,
                objective: Objective, *, time_limit: float, seed: int | None) -> PlannedPath:
    """Plan with OMPL planner ``name`` (a key of :data:`PLANNERS`) for ``time_limit`` seconds."""
    if not objective.geometric:
        raise PlanningError("OMPL planners optimise the continuous cost_distance metric; "
                            "pass objective='cost_distance' (cell_sum counts grid cells)")
    method = f"ompl:{name}"
    began = time.perf_counter()
    grid_optimum = grid_search(grid, start, goal, objective, 8, False)
    if not grid_optimum.found:
        # A continuous path crosses a 4-connected chain of free cells (it may pass a corner
        # only when all four cells there are free) — which is what the 8-connected moves without
        # corner cutting reach — so none exists: say so now rather than after the time limit.
        return PlannedPath.not_found(f"no path: the goal {goal} is not reachable from the start {start}",
                                     expanded=grid_optimum.expanded, seconds=time.perf_counter() - began,
                                     objective=objective.name, method=method)
    if start == goal:
        return PlannedPath(cells=np.array([start], dtype=np.int64), cost=0.0, expanded=0,
                    seconds=time.perf_counter() - began, objective=objective.name, method=method)
    from ompl import base as ob
    from ompl import geometric as og
    from ompl import util as ou

    ou.setLogLevel(ou.LOG_ERROR)
    note = _apply_seed(seed)
    metric = _Metric(grid)
    validator_class, objective_classes = _classes()
    # (heading-dependent costs that differ both ways: the generic objective, see LENGTH_UNITS)
    in_length_units = name in LENGTH_UNITS and metric.symmetric
    height, width = grid.shape
    space = ob.RealVectorStateSpace(2)
    bounds = ob.RealVectorBounds(2)
    bounds.setLow(0, -0.5)
    bounds.setHigh(0, height - 0.5)
    bounds.setLow(1, -0.5)
    bounds.setHigh(1, width - 0.5)
    space.setBounds(bounds)
    si = ob.SpaceInformation(space)
    si.setStateValidityChecker(metric.valid)
    # The validator gets its own SpaceInformation: built on ``si`` it would keep ``si`` alive
    # while ``si`` holds it, a cycle through C++ that Python never frees (nanobind then
    # reports leaks at exit). Our checkMotion does not use the SpaceInformation it is given.
    si.setMotionValidator(validator_class(ob.SpaceInformation(space), metric))
    si.setup()
    problem = ob.ProblemDefinition(si)
    start_state, goal_state = space.allocState(), space.allocState()
    start_state[0], start_state[1] = float(start[0]), float(start[1])
    goal_state[0], goal_state[1] = float(goal[0]), float(goal[1])
    problem.setStartAndGoalStates(start_state, goal_state)
    costmap_objective = objective_classes[in_length_units](si, metric)
    # Good enough: a path no dearer than the exact grid optimum without corner cutting (a
    # polyline OMPL could return itself); the planner stops there, or at its time limit.
    units = metric.min_cost if in_length_units else 1.0
    costmap_objective.setCostThreshold(ob.Cost(grid_optimum.cost * STOP_AT / units))
    problem.setOptimizationObjective(costmap_objective)
    planner = getattr(og, PLANNERS[name])(si)
    planner.setProblemDefinition(problem)
    planner.setup()

    status = planner.solve(time_limit)
    # (not PlannerData: after BIT*.getPlannerData the objects leak at exit)
    added = metric.segments
    exact = problem.hasExactSolution()
    points = None
    if exact:
        solution = problem.getSolutionPath()
        points = np.array([[solution.getState(i)[0], solution.getState(i)[1]]
                           for i in range(solution.getStateCount())], dtype=np.float64)
    seconds = time.perf_counter() - began
    if points is None:
        message = f"no path found within {time_limit:g} s (OMPL status: {status})"
        return PlannedPath.not_found("; ".join(m for m in (message, note) if m), expanded=added,
                              seconds=seconds, objective=objective.name, method=method)
    cost = float(oriented_polyline_cost(metric.layers, points))
    path = PlannedPath(cells=polyline_cells(points), cost=cost, expanded=added, seconds=seconds,
                       message=note, objective=objective.name, method=method, points=points)
    return _with_p_through(grid, path)


@dataclass(frozen=True)
class OmplMethod:
    """``ompl:<planner>``: OMPL planner ``planner`` (a key of :data:`PLANNERS`) on the costmap's
    plane, measured with the exact cost_distance metric; on an oriented costmap (all but
    :data:`UNORIENTED`) each motion in the heading bin of its direction."""

    planner: str
    default_objective: str = "cost_distance"
    continuous: bool = True

    @property
    def oriented(self) -> bool:
        """Every planner but BIT*: on an oriented costmap whose opposite headings differ BIT* ran
        on inside its solve far past its time limit (over 200 s for 3 s, in the test suite),
        so it is not offered there."""
        return self.planner not in UNORIENTED

    @property
    def name(self) -> str:
        return f"ompl:{self.planner}"

    def search(self, grid: Grid, start: tuple[int, int], goal: tuple[int, int],
               objective: Objective, options: SearchOptions) -> PlannedPath:
        time_limit = DEFAULT_TIME_LIMIT if options.time_limit is None else options.time_limit
        return ompl_search(grid, start, goal, self.planner, objective, time_limit=time_limit,
                           seed=options.seed)


METHODS = tuple(OmplMethod(planner) for planner in PLANNERS)
