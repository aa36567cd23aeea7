"""OMPL planners and the continuous metric they are measured with."""

from __future__ import annotations

import math

import numpy as np
import pytest

import planner
from planner.grid import prepare
from planner.methods.ompl import STOP_AT
from planner.objectives import path_cost
from planner.synthetic import smooth_costmap
from planner.traversal import point_free, polyline_cells, polyline_cost, segment_cost
from tests.testkit.timing import loaded_limit


def padded(costmap):
    grid = prepare(costmap)
    return grid.padded()


def crossing_reference(costmap, p0, p1):
    """Independent exact integral: split the segment at every grid-line crossing (numpy),
    take each piece's cell from its midpoint."""
    p0, p1 = np.asarray(p0, float), np.asarray(p1, float)
    ts = [0.0, 1.0]
    for axis in range(2):
        a, b = p0[axis], p1[axis]
        if a != b:
            lines = np.arange(math.floor(min(a, b) - 0.5) + 0.5, max(a, b), 1.0)
            ts.extend(((lines - a) / (b - a)).tolist())
    ts = np.unique(np.clip(ts, 0.0, 1.0))
    mid = 0.5 * (ts[:-1] + ts[1:])
    points = p0 + mid[:, None] * (p1 - p0)
    cells = np.floor(points + 0.5).astype(int)
    return float(np.sum(np.diff(ts) * np.linalg.norm(p1 - p0) * costmap[cells[:, 0], cells[:, 1]]))


def test_segment_cost_is_the_exact_integral_of_the_costmap():
    rng = np.random.default_rng(0)
    costmap = rng.uniform(1.0, 10.0, size=(30, 40))
    cost = padded(costmap)
    for _ in range(300):
        p0 = rng.uniform([-0.4, -0.4], [29.4, 39.4])
        p1 = rng.uniform([-0.4, -0.4], [29.4, 39.4])
        expected = crossing_reference(costmap, p0, p1)
        assert segment_cost(cost, *p0, *p1) == pytest.approx(expected, rel=1e-9)
    # and a dense-sampling check of the reference itself
    p0, p1 = (0.2, 0.3), (25.7, 31.1)
    t = (np.arange(200_000) + 0.5) / 200_000
    samples = np.floor(np.outer(1 - t, p0) + np.outer(t, p1) + 0.5).astype(int)
    sampled = np.mean(costmap[samples[:, 0], samples[:, 1]]) * math.hypot(25.5, 30.8)
    assert crossing_reference(costmap, p0, p1) == pytest.approx(sampled, rel=1e-4)


def test_grid_steps_cost_exactly_the_cost_distance_objective():
    rng = np.random.default_rng(1)
    costmap = rng.uniform(1.0, 10.0, size=(40, 40))
    path = planner.plan(costmap, (0, 0), (39, 30), objective="cost_distance")
    cost = padded(costmap)
    assert polyline_cost(cost, path.cells.astype(float)) == pytest.approx(path.cost, rel=1e-12)
    assert polyline_cells(path.cells.astype(float)).tolist() == path.cells.tolist()
    assert path_cost(costmap, path.cells, "cost_distance") == pytest.approx(path.cost, rel=1e-12)


def test_a_stretch_along_a_cell_edge_costs_the_mean_of_both_sides():
    costmap = np.array([[2.0, 4.0], [6.0, 8.0]])
    cost = padded(costmap)
    assert segment_cost(cost, 0.5, 0.0, 0.5, 1.0) == pytest.approx(0.5 * 4.0 + 0.5 * 6.0)


def test_motions_never_touch_blocked_cells_not_even_at_a_corner():
    costmap = np.ones((3, 3))
    costmap[0, 1] = np.nan
    cost = padded(costmap)
    assert math.isinf(segment_cost(cost, 0, 0, 1, 1))  # through the corner of (0, 1)
    assert math.isinf(segment_cost(cost, 0.5, 0.0, 0.5, 2.0))  # along the edge of (0, 1)
    assert math.isinf(segment_cost(cost, 0.0, 0.0, 0.0, 2.0))  # through it
    assert math.isinf(segment_cost(cost, 2.0, 2.0, 0.5, 1.0))  # ends on its edge
    assert math.isfinite(segment_cost(cost, 0.0, 0.0, 1.0, 0.9))  # passes just beside it
    assert math.isfinite(segment_cost(cost, 1.0, 0.0, 1.0, 2.0))
    assert not point_free(cost, 0.5, 0.5) and point_free(cost, 0.4, 0.4)
    assert math.isinf(segment_cost(cost, 0.0, 0.0, 0.0, -0.5))  # onto the map's outer edge
    # random segments: whenever a dense sample falls in a blocked cell, the motion is invalid
    rng = np.random.default_rng(2)
    costmap = rng.uniform(1.0, 3.0, size=(20, 20))
    costmap[rng.random(costmap.shape) < 0.1] = np.nan
    cost = padded(costmap)
    crossing = 0
    for _ in range(500):
        p0, p1 = rng.uniform(-0.4, 19.4, size=2), rng.uniform(-0.4, 19.4, size=2)
        t = np.linspace(0.0, 1.0, 4001)[:, None]
        cells = np.floor(p0 + t * (p1 - p0) + 0.5).astype(int)
        hits = np.isnan(costmap[cells[:, 0], cells[:, 1]]).any()
        crossing += hits
        if hits:
            assert math.isinf(segment_cost(cost, *p0, *p1))
        elif math.isfinite(segment_cost(cost, *p0, *p1)):
            assert segment_cost(cost, *p0, *p1) == pytest.approx(
                crossing_reference(costmap, p0, p1), rel=1e-9)
    assert crossing > 100


def assert_never_touches_blocked(costmap, path):
    cost = padded(costmap)
    points = path.points
    assert tuple(points[0]) == tuple(path.cells[0]) and tuple(points[-1]) == tuple(path.cells[-1])
    for p0, p1 in zip(points[:-1], points[1:]):
        assert math.isfinite(segment_cost(cost, *p0, *p1))
        t = np.linspace(0.0, 1.0, 2001)[:, None]
        cells = np.floor(p0 + t * (p1 - p0) + 0.5).astype(int)
        assert np.isfinite(costmap[cells[:, 0], cells[:, 1]]).all()
    assert np.isfinite(costmap[path.cells[:, 0], path.cells[:, 1]]).all()


# One planner in the fast tier; the others (about 3 s) in the slow one.
@pytest.mark.parametrize("method", [pytest.param(m, marks=pytest.mark.slow) for m in ("ompl:bitstar", "ompl:informedrrtstar", "ompl:sorrtstar")]
                         + ["ompl:rrtstar"])
def test_ompl_stops_once_it_beats_the_grid_optimum(method):
    costmap = smooth_costmap(256)
    start, goal = (5, 5), (250, 250)
    grid = planner.plan(costmap, start, goal, objective="cost_distance", corner_cutting=False)
    # the time limit is wall-clock time: scaled by the load per core, as the suite's other bounds
    path = planner.plan(costmap, start, goal, objective="cost_distance", method=method,
                        time_limit=loaded_limit(10.0), seed=1)
    assert path.found and path.method == method
    assert tuple(path.cells[0]) == start and tuple(path.cells[-1]) == goal
    gap = path.cost / grid.cost - 1.0
    print(f"{method}: cost {path.cost:.2f}, grid optimum {grid.cost:.2f}, gap {100 * gap:+.2f} % "
          f"in {path.seconds:.2f} s")
    assert gap <= STOP_AT - 1.0           # within 0.1 % of the grid's path: where it stops
    assert path.seconds < loaded_limit(9.0)  # long before the time limit (about 0.2-1 s here, idle)
    assert path.cost == pytest.approx(polyline_cost(padded(costmap), path.points), rel=1e-12)
    assert_never_touches_blocked(costmap, path)


def test_ompl_reports_no_path_at_once():
    costmap = np.ones((40, 40))
    costmap[10, :] = np.nan
    path = planner.plan(costmap, (0, 0), (30, 30), objective="cost_distance",
                        method="ompl:bitstar", time_limit=5.0)
    assert not path.found and "no path" in path.message and path.seconds < 1.0
    # a diagonal gap between two blocked cells is no way through either
    costmap = np.ones((5, 5))
    costmap[2, :] = np.nan
    costmap[2, 2] = 1.0
    costmap[1, 1:4] = np.nan
    costmap[1, 2] = 1.0
    costmap[2, 2] = np.nan
    costmap[2, 3] = 1.0  # (1, 2) and (2, 3) touch only at a corner
    assert not planner.plan(costmap, (0, 0), (4, 4), objective="cost_distance",
                            method="ompl:rrtstar").found


def test_ompl_start_equal_to_goal():
    path = planner.plan(np.ones((5, 5)), (2, 2), (2, 2), objective="cost_distance", method="ompl:bitstar")
    assert path.found and path.cost == 0.0 and path.cells.tolist() == [[2, 2]]


def test_objective_defaults_to_the_methods_natural_one():
    costmap = np.ones((5, 5))
    continuous = planner.plan(costmap, (0, 0), (4, 4), objective=None, method="ompl:bitstar", seed=1)
    grid = planner.plan(costmap, (0, 0), (4, 4), objective=None)
    assert continuous.objective == "cost_distance" and continuous.cost == pytest.approx(4 * np.sqrt(2), rel=1e-3)
    assert grid.objective == "cell_sum" and grid.cost == 5.0


@pytest.mark.parametrize("options, message", [
    ({"method": "ompl:prm"}, "unknown OMPL planner 'prm'"),
    ({"method": "ompl:bitstar", "objective": "cell_sum"}, "pass objective='cost_distance'"),
])
def test_ompl_bad_options(options, message):
    with pytest.raises(planner.PlanningError, match=message):
        planner.plan(np.ones((5, 5)), (0, 0), (4, 4), **options)


def test_a_later_seed_is_reported_as_not_applied():
    costmap = np.ones((20, 20))
    # the limit is wall time: at load 12-19 a fixed 0.1 s left RRT* too little CPU to find a path
    planner.plan(costmap, (0, 0), (19, 19), objective="cost_distance", method="ompl:rrtstar",
                 time_limit=loaded_limit(0.1), seed=11)
    later = planner.plan(costmap, (0, 0), (19, 19), objective="cost_distance",
                         method="ompl:rrtstar", time_limit=loaded_limit(0.1), seed=12)
    assert later.found and "seed 12 not applied" in later.message
