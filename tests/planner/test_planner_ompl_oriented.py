"""OMPL on oriented costmaps [K, H, W]: each motion costs the integral over its heading's bin.

Under any heading-free costmap the cost_distance metric is symmetric (a motion costs the same
both ways), so a plan A → B and its reverse B → A cost the same; a costmap whose bins differ
makes them differ, and the path follows the cheap heading."""

from __future__ import annotations

import math

import numpy as np
import pytest

import planner
from planner.grid import prepare
from planner.methods.ompl import _Metric
from planner.traversal import (oriented_polyline_cost, oriented_segment_cost, polyline_cost,
                               polyline_crossings, segment_cost)
from planner.world import world_path
from tests.planner.reference_bins import heading_layer
from tests.testkit.timing import loaded_limit


@pytest.mark.parametrize("headings", [1, 4, 16])
def test_a_segment_costs_the_integral_over_its_headings_bin(headings):
    rng = np.random.default_rng(headings)
    costmap = rng.uniform(1.0, 9.0, size=(headings, 12, 15))
    costmap[:, 6, 7] = np.inf
    layers = prepare(costmap).padded_layers()
    for _ in range(300):
        p0, p1 = rng.uniform((-0.5, -0.5), (11.5, 14.5), size=(2, 2))
        got = oriented_segment_cost(layers, *p0, *p1)
        expected = segment_cost(heading_layer(layers, *(p1 - p0)), *p0, *p1)
        assert got == pytest.approx(expected, rel=1e-12) or (math.isinf(got) and math.isinf(expected))
    # the axes and diagonals: with K = 4 the diagonals lie between two bins (their mean)
    for d_row, d_col in [(0, 1), (1, 0), (1, 1), (-1, 1), (0, -3), (-2, -2)]:
        p0 = np.array([3.0, 4.0])
        got = oriented_segment_cost(layers, *p0, *(p0 + (d_row, d_col)))
        assert got == pytest.approx(segment_cost(heading_layer(layers, d_row, d_col), *p0, *(p0 + (d_row, d_col))),
                                    rel=1e-12)


@pytest.mark.parametrize("headings", [4, 16])
def test_between_cell_centres_it_is_the_grid_cost_distance(headings):
    costmap = np.random.default_rng(3).uniform(1.0, 9.0, size=(headings, 25, 30)).astype(np.float32)
    path = planner.plan(costmap, (1, 2), (23, 27), objective="cost_distance", corner_cutting=False)
    layers = prepare(costmap).padded_layers()
    assert oriented_polyline_cost(layers, path.cells.astype(np.float64)) == pytest.approx(path.cost, rel=1e-9)


def one_way_costmap() -> np.ndarray:
    """[16, 30, 40]: a heading within 67.5° of −col (bins 5..11, 101.25°..258.75°) costs 8 in
    rows 0..14; every other heading, and every heading in rows 15..29, costs 1."""
    costmap = np.ones((16, 30, 40))
    costmap[5:12, :15, :] = 8.0
    return costmap


@pytest.mark.slow  # two anytime plans of up to 3 s (4 s in the fast tier at load 8)
def test_the_path_follows_the_cheap_heading():
    costmap = one_way_costmap()
    east, west = (5, 3), (5, 36)
    westward = planner.plan(costmap, west, east, method="ompl:sorrtstar", time_limit=3.0, seed=4)
    eastward = planner.plan(costmap, east, west, method="ompl:sorrtstar", time_limit=3.0, seed=4)
    print(f"westward {westward.cost:.3f} in {westward.seconds:.2f} s, eastward {eastward.cost:.3f} in "
          f"{eastward.seconds:.2f} s")
    assert westward.found and eastward.found
    # a heading-free cost would make both ways cost the same; here the way back costs far more
    # than the way out, and avoids the straight line (33 cells at 8 a cell: 264)
    assert eastward.cost == pytest.approx(33.0, rel=1e-2)  # the straight line (sampled: to 1 %)
    # (the oriented grid optimum: 10 rows up, 33 cells west above row 14 and 10 down: 53)
    assert 1.2 * eastward.cost < westward.cost < 0.25 * 33 * 8.0
    assert np.abs(westward.points[:, 0] - 5.0).max() > 1.0 and np.abs(eastward.points[:, 0] - 5.0).max() < 1.0
    layers = prepare(costmap).padded_layers()
    for path, start, goal in [(westward, west, east), (eastward, east, west)]:
        assert path.cost == pytest.approx(oriented_polyline_cost(layers, path.points), rel=1e-12)
        grid = planner.plan(costmap, start, goal, objective="cost_distance", corner_cutting=False)
        assert path.cost <= grid.cost * 1.01  # at (or below) the oriented grid optimum, to 1 %


def test_bitstar_is_refused_on_oriented_costmaps():
    with pytest.raises(planner.PlanningError, match=r"ompl:bitstar takes an unoriented \[H, W\] costmap"):
        planner.plan(one_way_costmap(), (5, 36), (5, 3), method="ompl:bitstar")
    assert "ompl:bitstar" not in planner.methods.oriented_method_names()
    assert "ompl:sorrtstar" in planner.methods.oriented_method_names()


@pytest.mark.slow  # two SORRT* plans, the first refining until its time limit (about 0.7 s of CPU)
def test_a_cell_passable_in_one_heading_is_crossed_only_that_way():
    costmap = np.ones((4, 15, 15))
    costmap[[0, 2, 3], 7, :] = np.nan  # row 7: only motions towards +row (bin 1: headings 45°..135°)
    up = planner.plan(costmap, (2, 7), (12, 7), method="ompl:sorrtstar", time_limit=5.0)
    assert up.found and up.cost == pytest.approx(10.0, rel=2e-3)
    down = planner.plan(costmap, (12, 7), (2, 7), method="ompl:sorrtstar", time_limit=5.0)
    assert not down.found and "no path" in down.message and down.seconds < 1.0


def identical_bins_costmap() -> np.ndarray:
    costmap = np.random.default_rng(5).uniform(1.0, 5.0, size=(40, 50))
    costmap[10:30, 20] = np.nan
    return costmap


def test_identical_bins_measure_like_the_unoriented_costmap():
    costmap = identical_bins_costmap()
    flat = prepare(costmap).padded_layers()
    assert flat.shape == (1, 42, 52)
    for stacked in (prepare(costmap[None]).padded_layers(), prepare(np.repeat(costmap[None], 16, axis=0)).padded_layers()):
        rng = np.random.default_rng(6)
        for _ in range(200):
            p0, p1 = rng.uniform((-0.5, -0.5), (39.5, 49.5), size=(2, 2))
            assert oriented_segment_cost(stacked, *p0, *p1) == segment_cost(flat[0], *p0, *p1)
    # and the planners get the same objective (the path-length one, symmetric)
    assert _Metric(prepare(np.repeat(costmap[None], 16, axis=0))).symmetric
    assert not _Metric(prepare(one_way_costmap())).symmetric

@pytest.mark.slow  # three anytime plans of up to 2 s each
@pytest.mark.parametrize("headings", [None, 1, 16])
def test_identical_bins_plan_like_the_unoriented_costmap(headings):
    costmap = identical_bins_costmap()
    layers = costmap if headings is None else np.repeat(costmap[None], headings, axis=0)
    grid = planner.plan(layers, (2, 2), (37, 47), objective="cost_distance", corner_cutting=False)
    path = planner.plan(layers, (2, 2), (37, 47), method="ompl:rrtstar", time_limit=loaded_limit(2.0))
    # (random costs: RRT* gets within a few per cent in 2 s of an idle machine's wall-clock time,
    # with or without bins alike)
    assert path.found and path.cost <= grid.cost * 1.1
    assert path.cost == pytest.approx(polyline_cost(prepare(costmap).padded(), path.points), rel=1e-12)


def test_p_through_and_pose_costs_read_each_motions_bin():
    costmap = one_way_costmap()
    p_stuck = np.full(costmap.shape, 0.01)
    p_stuck[5:12] = 0.2  # moving towards −col is risky
    path = planner.plan(costmap, (5, 36), (5, 3), method="ompl:rrtconnect", p_stuck=p_stuck)
    assert path.found
    cells, segment = polyline_crossings(path.points)
    steps = np.diff(path.points, axis=0)
    expected = np.prod([1.0 - heading_layer(p_stuck, *steps[k])[row, col] for (row, col), k in zip(cells, segment)])
    assert path.p_through == pytest.approx(expected, rel=1e-12) and path.p_unknown == 0
    assert path.cells.tolist() == cells.tolist()
    assert path.p_through < (1 - 0.01) ** len(cells)  # it crossed cells heading towards −col
    world = world_path(path, costmap, planner.GridGeometry(1.0))
    steps = np.diff(path.points, axis=0)
    for i, (row, col) in enumerate(np.floor(path.points + 0.5).astype(int)):
        d_row, d_col = steps[max(i - 1, 0)]  # the motion arriving there (the start: leaving it)
        assert world.costs[i] == heading_layer(costmap, d_row, d_col)[row, col]
