"""Grid planner: exact optima against scikit-image's MCP, semantics of blocked cells, errors."""

from __future__ import annotations

import math

import numpy as np
import pytest
from skimage.graph import MCP, MCP_Geometric

import planner
from planner.objectives import path_cost
from tests.testkit.timing import loaded_limit

REFERENCE = {"cell_sum": MCP, "cost_distance": MCP_Geometric}


def reference_cost(costmap, start, goal, objective, connectivity):
    """Optimal cost from scikit-image (blocked cells given as +inf, which MCP ignores)."""
    mcp = REFERENCE[objective](costmap, fully_connected=connectivity == 8)
    cumulative, _ = mcp.find_costs([start], [goal])
    return float(cumulative[goal])


def assert_valid_path(path, costmap, start, goal, connectivity):
    cells = path.cells
    assert tuple(cells[0]) == start and tuple(cells[-1]) == goal
    steps = np.abs(np.diff(cells, axis=0))
    assert steps.max(initial=0) <= 1
    if connectivity == 4:
        assert np.all(steps.sum(axis=1) == 1)
    assert np.all(np.isfinite(costmap[cells[:, 0], cells[:, 1]]))


@pytest.mark.parametrize("objective", ["cell_sum", "cost_distance"])
@pytest.mark.parametrize("connectivity", [4, 8])
@pytest.mark.parametrize("method", ["astar", "dijkstra"])
def test_random_costmaps_match_scikit_image(objective, connectivity, method):
    rng = np.random.default_rng(connectivity + 10 * len(objective))
    for _ in range(6):
        shape = tuple(rng.integers(5, 60, size=2))
        costmap = rng.uniform(1.0, 10.0, size=shape)
        start = tuple(int(v) for v in rng.integers(0, shape))
        goal = tuple(int(v) for v in rng.integers(0, shape))
        path = planner.plan(costmap, start, goal, objective=objective,
                            connectivity=connectivity, method=method)
        expected = reference_cost(costmap, start, goal, objective, connectivity)
        assert path.found
        assert path.cost == pytest.approx(expected, rel=1e-9)
        assert path_cost(costmap, path.cells, objective) == pytest.approx(path.cost, rel=1e-12)
        assert_valid_path(path, costmap, start, goal, connectivity)


@pytest.mark.parametrize("objective", ["cell_sum", "cost_distance"])
@pytest.mark.parametrize("connectivity", [4, 8])
def test_nan_and_lethal_cells_are_impassable_like_infinite_costs(objective, connectivity):
    rng = np.random.default_rng(7 + connectivity)
    checked = 0
    for _ in range(12):
        costmap = rng.uniform(1.0, 10.0, size=(40, 50))
        costmap[rng.random(costmap.shape) < 0.15] = np.nan
        costmap[rng.random(costmap.shape) < 0.10] = 200.0 + rng.random()
        start, goal = (0, 0), (39, 49)
        costmap[start] = costmap[goal] = 1.0
        blocked = np.where(np.isnan(costmap) | (costmap >= 100.0), np.inf, costmap)
        expected = reference_cost(blocked, start, goal, objective, connectivity)
        for method in ("astar", "dijkstra"):
            path = planner.plan(costmap, start, goal, objective=objective, lethal=100.0,
                                connectivity=connectivity, method=method)
            if math.isinf(expected):
                assert not path.found and "no path" in path.message
                assert path.cells.shape == (0, 2) and math.isinf(path.cost)
                continue
            checked += 1
            assert path.cost == pytest.approx(expected, rel=1e-9)
            assert_valid_path(path, blocked, start, goal, connectivity)
    assert checked >= 6  # most random maps do have a path


def test_unknown_cost_makes_nan_cells_passable():
    costmap = np.ones((3, 5))
    costmap[:, 2] = np.nan
    assert not planner.plan(costmap, (1, 0), (1, 4)).found
    path = planner.plan(costmap, (1, 0), (1, 4), unknown_cost=7.0)
    assert path.found and path.cost == pytest.approx(1 + 1 + 7 + 1 + 1)
    # an unknown cost at or above lethal keeps them blocked
    assert not planner.plan(costmap, (1, 0), (1, 4), unknown_cost=7.0, lethal=5.0).found


def test_a_reused_search_state_stays_exact_across_its_generation_wraps():
    # one pooled state serves a large map's and a small map's searches in turn, wrapping its
    # one-byte generation (planner.search_rules.MAX_GEN) several times: no stale mark may count
    from planner.search_rules import MAX_GEN

    rng = np.random.default_rng(7)
    maps = [rng.uniform(1, 9, (40, 40)), rng.uniform(1, 9, (5, 7))]
    for i in range(3 * (MAX_GEN + 1)):
        costmap = maps[i % 2]
        start = tuple(int(x) for x in rng.integers(0, costmap.shape))
        goal = tuple(int(x) for x in rng.integers(0, costmap.shape))
        for objective in ("cell_sum", "cost_distance"):
            path = planner.plan(costmap, start, goal, objective=objective)
            assert path.cost == pytest.approx(reference_cost(costmap, start, goal, objective, 8), rel=1e-12)


def test_astar_finds_dijkstras_optimum_with_fewer_expansions_on_open_maps():
    rng = np.random.default_rng(3)
    costmap = np.ones((200, 200))
    costmap[rng.random(costmap.shape) < 0.05] = 50.0
    for objective in ("cell_sum", "cost_distance"):
        for corner_cutting in (True, False):
            options = dict(objective=objective, corner_cutting=corner_cutting, lethal=40.0)
            astar = planner.plan(costmap, (5, 3), (190, 170), method="astar", **options)
            dijkstra = planner.plan(costmap, (5, 3), (190, 170), method="dijkstra", **options)
            assert astar.cost == pytest.approx(dijkstra.cost, rel=1e-12)
            assert astar.expanded < dijkstra.expanded / 3


def test_corner_cutting_forbids_diagonals_past_blocked_cells():
    costmap = np.ones((2, 2))
    costmap[0, 1] = np.nan
    cut = planner.plan(costmap, (0, 0), (1, 1), objective="cost_distance")
    assert cut.cells.tolist() == [[0, 0], [1, 1]] and cut.cost == pytest.approx(math.sqrt(2))
    around = planner.plan(costmap, (0, 0), (1, 1), objective="cost_distance", corner_cutting=False)
    assert around.cells.tolist() == [[0, 0], [1, 0], [1, 1]] and around.cost == pytest.approx(2.0)
    costmap[1, 0] = np.nan
    assert not planner.plan(costmap, (0, 0), (1, 1), corner_cutting=False).found
    # 4-connectivity never cuts corners
    assert not planner.plan(costmap, (0, 0), (1, 1), connectivity=4).found


def test_cell_sum_counts_start_and_goal_and_diagonals_like_axial_steps():
    costmap = np.array([[2.0, 3.0, 4.0], [5.0, 6.0, 7.0], [8.0, 9.0, 10.0]])
    path = planner.plan(costmap, (0, 0), (2, 2))
    assert path.cells.tolist() == [[0, 0], [1, 1], [2, 2]]
    assert path.cost == 18.0
    geometric = planner.plan(costmap, (0, 0), (2, 2), objective="cost_distance")
    assert geometric.cost == pytest.approx(math.sqrt(2) * (4.0 + 8.0))


def test_start_equal_to_goal():
    costmap = np.full((3, 3), 4.0)
    path = planner.plan(costmap, (1, 1), (1, 1))
    assert path.found and path.cells.tolist() == [[1, 1]] and path.cost == 4.0
    assert planner.plan(costmap, (1, 1), (1, 1), objective="cost_distance").cost == 0.0


@pytest.mark.parametrize("start, goal, message", [
    ((5, 0), (0, 0), r"start \(5, 0\) is off the map"),
    ((0, 0), (0, -1), r"goal \(0, -1\) is off the map"),
    ((1, 1), (0, 0), r"start \(1, 1\) is on a blocked cell: unknown \(NaN\)"),
    ((0, 0), (2, 2), r"goal \(2, 2\) is on a blocked cell: impassable \(cost 100.0\)"),
    ((0.5, 0), (0, 0), "start must be a \\(row, col\\) pair of integers"),
    ("ab", (0, 0), "start must be a \\(row, col\\) pair"),
])
def test_bad_start_or_goal_is_a_clear_error(start, goal, message):
    costmap = np.ones((3, 3))
    costmap[1, 1] = np.nan
    costmap[2, 2] = 100.0
    with pytest.raises(planner.PlanningError, match=message):
        planner.plan(costmap, start, goal, lethal=50.0)


@pytest.mark.parametrize("costmap, options, message", [
    (np.ones(5), {}, "2-D array"),
    (np.ones((0, 3)), {}, "empty"),
    (np.array([["a", "b"]]), {}, "real numbers"),
    (np.array([[1.0, 0.0]]), {}, r"1 cells with cost <= 0 \(first at row 0, col 1"),
    (np.array([[1.0, -2.0]]), {}, "costs must be positive"),
    (np.ones((2, 2)), {"objective": "length"}, "unknown objective 'length'"),
    (np.ones((2, 2)), {"connectivity": 6}, "connectivity must be 4 or 8"),
    (np.ones((2, 2)), {"method": "bfs"}, "unknown method 'bfs'"),
    (np.ones((2, 2)), {"lethal": 0.0}, "lethal must be positive"),
    (np.ones((2, 2)), {"unknown_cost": float("nan")}, "unknown_cost must be positive"),
    (np.ones((2, 2)), {"time_limit": -1}, "time_limit must be positive"),
    (np.ones((2, 2)), {"seed": -3}, "seed must be a non-negative integer"),
    (np.ones((2, 2)), {"seed": 1.5}, "seed must be a non-negative integer"),
])
def test_bad_costmap_or_option_is_a_clear_error(costmap, options, message):
    with pytest.raises(planner.PlanningError, match=message):
        planner.plan(costmap, (0, 0), (0, 1), **options)


def test_planning_error_is_a_value_error():
    assert issubclass(planner.PlanningError, ValueError)


def test_time_limit_stops_the_search_with_a_clear_result():
    costmap = np.random.default_rng(0).uniform(1.0, 10.0, size=(1500, 1500))
    # the same call once first: its kernels' load (or compile, on a stale numba cache) is timed
    # inside the first search's seconds and is not what the limit bounds
    planner.plan(costmap, (0, 0), (1499, 1499), method="dijkstra", time_limit=1e-9)
    path = planner.plan(costmap, (0, 0), (1499, 1499), method="dijkstra", time_limit=0.005)
    assert not path.found and "time limit" in path.message
    assert 0 < path.expanded < costmap.size
    assert path.seconds < loaded_limit(1.0)
    # a generous limit changes nothing
    small = costmap[:100, :100]
    limited = planner.plan(small, (0, 0), (99, 99), time_limit=60.0)
    assert limited.cost == planner.plan(small, (0, 0), (99, 99)).cost


def test_integer_and_float32_costmaps_are_accepted():
    costmap = np.random.default_rng(1).integers(1, 9, size=(20, 30))
    expected = reference_cost(costmap.astype(float), (0, 0), (19, 29), "cell_sum", 8)
    assert planner.plan(costmap, (0, 0), (19, 29)).cost == expected
    assert planner.plan(costmap.astype(np.float32), (0, 0), (19, 29)).cost == expected
    assert planner.plan(costmap.tolist(), (0, 0), (19, 29)).cost == expected


@pytest.mark.parametrize("objective", ["cell_sum", "cost_distance"])
def test_float32_costmaps_plan_exactly_like_their_float64_copies(objective):
    costmap = np.random.default_rng(5).uniform(1.0, 10.0, size=(80, 90)).astype(np.float32)
    costmap[np.random.default_rng(6).random(costmap.shape) < 0.1] = np.nan
    costmap[0, 0] = costmap[79, 89] = 1.0
    for unknown_cost in (None, 2.5, 2.1):  # 2.1 is not a float32: planned in float64
        options = dict(objective=objective, unknown_cost=unknown_cost, lethal=9.5)
        single = planner.plan(costmap, (0, 0), (79, 89), **options)
        double = planner.plan(costmap.astype(np.float64), (0, 0), (79, 89), **options)
        assert single.cost == double.cost
        assert single.cells.tolist() == double.cells.tolist()
