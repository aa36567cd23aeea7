"""``planner.plan``: one entry point for every planner method (:mod:`planner.methods`), with the
options of :class:`planner.options.PlanOptions`."""

from __future__ import annotations

import functools
from dataclasses import replace
from collections.abc import Hashable
from typing import Any, cast

import numpy as np

from planner.errors import PlanningError
from planner.grid import Grid, endpoints, prepare
from planner.landmarks import building_slot
from planner.methods import SearchOptions, get_method, oriented_method_names
from planner.objectives import get_objective
from planner.options import PlanOptions
from planner.path import PlannedPath


def plan(costmap: np.ndarray, start: tuple[int, int], goal: tuple[int, int], *, sigma: np.ndarray | None = None,
         p_stuck: np.ndarray | None = None, options: PlanOptions | None = None, **fields: Any) -> PlannedPath:
    """Minimal-cost path on ``costmap`` [H, W] (or oriented [K, H, W]) from ``start`` to ``goal``
    (row, col cells), planned with ``options`` (:class:`~planner.options.PlanOptions`; default
    its defaults), any of its fields given as keywords replacing the options' ones.

    ``objective``: ``"cell_sum"`` (SPEC Eq. 2, sum of visited cells' costs, start and goal
    included) or ``"cost_distance"`` (step length × mean of its two cells' costs); None: the
    method's natural one, ``cell_sum`` for grid methods and ``cost_distance`` for OMPL (which
    integrates along motions and refuses ``cell_sum``). On an oriented costmap every move reads
    its cells' costs in the heading bin of its direction (docs/planner.md: the entered cell for
    cell_sum, the start cell in the first move's bin; both halves for cost_distance); an OMPL
    motion reads the bin of its own heading.
    ``risk`` = κ >= 0: plan on ``costmap + κ·sigma`` (``sigma`` of the costmap's shape; an
    entry whose mean or σ is NaN is unknown, under the unknown-cell rule below). ``p_stuck``
    (the costmap's shape, P(stuck) in [0, 1]) bounds each entry's P by the option ``p_max``
    and/or adds ``failure_cost·P/(1 − P)`` (:mod:`planner.failure`); the path then states
    ``p_through``.
    ``connectivity`` 4 or 8; with ``corner_cutting=False`` a diagonal step needs both axial
    cells it passes to be passable. NaN cells cost ``unknown_cost``, or are blocked when it is
    None; cells ``>= lethal`` and ``+inf`` cells are blocked; other costs must be > 0.
    ``method``: a name from :func:`planner.method_names`: ``"astar"`` or ``"dijkstra"`` (exact,
    same optimum), or ``"ompl:<planner>"`` (continuous, see :mod:`planner.methods.ompl`;
    measured with the cost_distance metric,
    ``connectivity`` and ``corner_cutting`` do not apply). ``time_limit`` in seconds (OMPL
    default 1 s; grid: none). ``seed`` only affects OMPL planners.

    Returns a :class:`PlannedPath`; ``found=False`` (with ``message``) when no path exists or the
    time ran out. Raises :class:`PlanningError` for a bad costmap or option, or a start or goal
    that is off the map or on a blocked cell.
    """
    options = _with_fields(options or DEFAULT_OPTIONS, fields)
    get_method(options.method)  # an unknown method is refused before the costmap is read
    return plan_prepared(prepared(costmap, sigma=sigma, p_stuck=p_stuck, options=options), start, goal, options)


DEFAULT_OPTIONS = PlanOptions()


def _with_fields(options: PlanOptions, fields: dict[str, Any]) -> PlanOptions:
    """``options`` with ``fields`` replaced; the same request's options made once (a
    ``dataclasses.replace`` and its checks cost ~15 µs, a fifth of a small plan's time)."""
    if not fields:
        return options
    # the default options are keyed by None: hashing a PlanOptions (all its fields) is most of
    # the look-up's cost on a cold cache
    key = cast(Hashable, (None if options is DEFAULT_OPTIONS else options,
                          tuple((name, type(value), value) for name, value in sorted(fields.items()))))
    try:
        hash(key)
    except TypeError:  # an unhashable value: made every time (and refused by the checks, if bad)
        return replace(options, **fields)
    return _replaced(key)


@functools.lru_cache(maxsize=256)
def _replaced(key: Hashable) -> PlanOptions:
    options, fields = cast(tuple, key)
    return replace(options or DEFAULT_OPTIONS, **{name: value for name, _, value in fields})


def prepared(costmap: np.ndarray, *, sigma: np.ndarray | None = None, p_stuck: np.ndarray | None = None,
             options: PlanOptions | None = None, landmarks: bool = True) -> Grid:
    """``costmap`` (and its ``sigma`` / ``p_stuck`` layers) checked and prepared under the
    ``options`` that act on its values (``unknown_cost``, ``lethal``, ``risk``, ``p_max``,
    ``failure_cost``): what :func:`plan_prepared` plans on, and what a caller planning many
    times on one costmap keeps (an oriented costmap's direction table is one O(8·H·W) pass).
    Such a grid builds landmarks from its second A* plan (:mod:`planner.landmarks`) unless
    ``landmarks`` is False (a bench timing the search alone)."""
    options = options or PlanOptions()
    grid = prepare(costmap, unknown_cost=options.unknown_cost, lethal=options.lethal, sigma=sigma, risk=options.risk,
                   p_stuck=p_stuck, p_max=options.p_max, failure_cost=options.failure_cost)
    return replace(grid, landmarks=building_slot()) if landmarks else grid


def plan_prepared(grid: Grid, start: tuple[int, int], goal: tuple[int, int], options: PlanOptions) -> PlannedPath:
    """:func:`plan` on a grid :func:`prepared` under the same ``options`` (their value options
    are not read again: the grid already holds them)."""
    planner_method = get_method(options.method)
    objective = options.objective if options.objective is not None else planner_method.default_objective
    spec = get_objective(objective)
    if grid.headings is not None and not planner_method.oriented:
        raise PlanningError(f"{options.method} takes an unoriented [H, W] costmap; this one is oriented "
                            f"{(grid.headings, *grid.shape)} (its state has no heading): plan it with "
                            f"{' or '.join(oriented_method_names())}, or pass one heading's layer")
    start, goal = endpoints(grid, start, goal)
    search_options = SearchOptions(connectivity=options.connectivity, corner_cutting=options.corner_cutting,
                                   time_limit=options.time_limit, seed=options.seed)
    return planner_method.search(grid, start, goal, spec, search_options)


def warm_up() -> float:
    """Load (or, on a fresh install, compile) the compiled search now; returns the seconds taken.

    The kernels are compiled with numba's on-disk cache: the first call in a process loads
    them (about 0.3 s), the very first call after an install compiles them (about 2 s). A
    service calls this at start-up so that its first request does not pay that.
    """
    import itertools
    import time

    from planner.methods.grid_search import grid_search

    began = time.perf_counter()
    # Numba compiles one signature per array type, and a read-only costmap (the service's, read
    # from its store without a copy) is another type than a writable one: both, or a server's
    # first plans compile them while it answers (22.7 and 42.2 CPU-s in two test servers).
    for dtype, writable in itertools.product((np.float32, np.float64), (True, False)):
        def typed(values: np.ndarray, dtype: type = dtype, writable: bool = writable) -> np.ndarray:
            values = values.astype(dtype)
            values.flags.writeable = writable
            return values
        plan(typed(np.ones((3, 3))), (0, 0), (2, 2))
        plan(typed(np.ones((8, 3, 3))), (0, 0), (2, 2))
        spread = typed(np.where(np.eye(3, dtype=bool), 1.0, 9.0))  # buckets: the kernel on two threads
        grid_search(prepare(spread), (0, 0), (2, 2), get_objective("cell_sum"), 8, True, threads=True)
    return time.perf_counter() - began
