"""Oriented costmaps [K, H, W] and risk (mean + κ·σ): exact optima against an explicit graph
solved by scipy.sparse.csgraph.dijkstra, a brute force over all paths, and the semantics."""

from __future__ import annotations

import itertools
import math
import warnings

import numpy as np
import pytest
from scipy.sparse import csr_matrix
from scipy.sparse.csgraph import dijkstra

import planner
from planner.objectives import path_cost, visited_costs
from tests.planner.reference_bins import heading_layer


def reference(costmap, start, goal, objective, connectivity=8, corner_cutting=True, unknown_cost=None,
              lethal=None):
    """Optimal cost on an explicit graph: nodes are cells (+ a virtual start node for cell_sum, whose
    edges carry the start cell in the first move's bin); edge u→v in direction d weighs c_d[v]
    (cell_sum) or |d|·(c_d[u] + c_d[v])/2 (cost_distance)."""
    costs = np.asarray(costmap, dtype=np.float64).copy()
    if unknown_cost is not None:
        costs[np.isnan(costs)] = unknown_cost
    costs[np.isnan(costs)] = np.inf
    if lethal is not None:
        costs[costs >= lethal] = np.inf
    _, height, width = costs.shape
    n = height * width
    source = n
    rows, cols, weights = [], [], []
    moves = [(dr, dc) for dr in (-1, 0, 1) for dc in (-1, 0, 1)
             if (dr, dc) != (0, 0) and (connectivity == 8 or dr == 0 or dc == 0)]
    for dr, dc in moves:
        layer = heading_layer(costs, dr, dc)
        for r, c in itertools.product(range(height), range(width)):
            vr, vc = r + dr, c + dc
            if not (0 <= vr < height and 0 <= vc < width):
                continue
            if dr and dc and not corner_cutting and not (np.isfinite(layer[vr, c]) and np.isfinite(layer[r, vc])):
                continue
            if objective == "cell_sum":
                weight = layer[vr, vc]
            else:
                weight = math.hypot(dr, dc) * 0.5 * (layer[r, c] + layer[vr, vc])
            if not np.isfinite(weight):
                continue
            rows.append(r * width + c)
            cols.append(vr * width + vc)
            weights.append(weight)
            if objective == "cell_sum" and (r, c) == tuple(start) and np.isfinite(layer[r, c]):
                rows.append(source)
                cols.append(vr * width + vc)
                weights.append(weight + layer[r, c])
    graph = csr_matrix((weights, (rows, cols)), shape=(n + 1, n + 1))
    origin = source if objective == "cell_sum" else start[0] * width + start[1]
    return float(dijkstra(graph, indices=origin)[goal[0] * width + goal[1]])


def assert_path(path, costmap, start, goal, objective):
    cells = path.cells
    assert tuple(cells[0]) == tuple(start) and tuple(cells[-1]) == tuple(goal)
    assert np.abs(np.diff(cells, axis=0)).max() <= 1
    assert path_cost(costmap, cells, objective) == pytest.approx(path.cost, rel=1e-12)


@pytest.mark.parametrize("headings", [4, 8, 16])
@pytest.mark.parametrize("objective", ["cell_sum", "cost_distance"])
@pytest.mark.parametrize("connectivity", [4, 8])
def test_oriented_optima_match_an_explicit_graph(headings, objective, connectivity):
    rng = np.random.default_rng(headings * 10 + connectivity + len(objective))
    compared = 0
    for _ in range(5):
        shape = (headings, *rng.integers(4, 14, size=2))
        costmap = rng.uniform(1.0, 10.0, size=shape)
        costmap[rng.random(shape) < 0.1] = np.nan
        costmap[rng.random(shape) < 0.1] = 50.0
        start = tuple(int(v) for v in rng.integers(0, shape[1:]))
        goal = tuple(int(v) for v in rng.integers(0, shape[1:]))
        costmap[:, start[0], start[1]] = costmap[:, goal[0], goal[1]] = 2.0
        for corner_cutting, unknown_cost, method in itertools.product((True, False), (None, 3.5),
                                                                       ("astar", "dijkstra")):
            options = dict(objective=objective, connectivity=connectivity, corner_cutting=corner_cutting,
                           unknown_cost=unknown_cost, lethal=40.0)
            expected = reference(costmap, start, goal, **options)
            path = planner.plan(costmap, start, goal, method=method, **options)
            if start == goal:
                assert path.cost == (0.0 if objective == "cost_distance" else 2.0)
            elif math.isinf(expected):
                assert not path.found
            else:
                assert path.found and path.cost == pytest.approx(expected, rel=1e-9)
                compared += 1
                filled = costmap if unknown_cost is None else np.where(np.isnan(costmap), unknown_cost, costmap)
                assert_path(path, filled, start, goal, objective)
    assert compared >= 16  # most random maps do have a path


@pytest.mark.parametrize("objective", ["cell_sum", "cost_distance"])
def test_no_path_beats_the_search_on_a_brute_force_of_every_simple_path(objective):
    """Edge-decomposable costs need no (cell, heading) states: the cell search finds the best of
    all paths, turns and all."""
    rng = np.random.default_rng(4)
    cells = list(itertools.product(range(3), range(3)))
    for _ in range(4):
        costmap = rng.uniform(1.0, 10.0, size=(8, 3, 3))
        best = math.inf

        def extend(path):
            nonlocal best
            if path[-1] == (2, 2):
                best = min(best, path_cost(costmap, np.array(path), objective))  # noqa: B023 - called within this iteration
                return
            for cell in cells:
                if cell not in path and max(abs(cell[0] - path[-1][0]), abs(cell[1] - path[-1][1])) == 1:
                    extend(path + [cell])

        extend([(0, 0)])
        assert planner.plan(costmap, (0, 0), (2, 2), objective=objective).cost == pytest.approx(best, rel=1e-12)


@pytest.mark.parametrize("objective", ["cell_sum", "cost_distance"])
def test_identical_bins_plan_like_the_unoriented_costmap(objective):
    costmap = np.random.default_rng(2).uniform(1.0, 10.0, size=(40, 50)).astype(np.float32)
    flat = planner.plan(costmap, (0, 0), (39, 49), objective=objective)
    oriented = planner.plan(np.stack([costmap] * 16), (0, 0), (39, 49), objective=objective)
    assert oriented.cost == flat.cost


def test_a_move_reads_the_bin_of_its_heading():
    # bin 0 (+x, increasing columns) is cheap, bin 2 of 8 (+y, increasing rows) and the rest dear
    costmap = np.full((8, 5, 5), 9.0)
    costmap[0] = 1.0
    path = planner.plan(costmap, (0, 0), (0, 4))
    assert path.cells.tolist() == [[0, c] for c in range(5)] and path.cost == 5.0
    back = planner.plan(costmap, (0, 4), (0, 0))          # heading π: bin 4, dear
    assert back.cost == 5 * 9.0
    costmap[2] = 1.0                                       # going up (+row) is now cheap too
    up = planner.plan(costmap, (0, 0), (4, 0), objective="cost_distance")
    assert up.cost == 4.0 and planner.plan(costmap, (4, 0), (0, 0), objective="cost_distance").cost == 36.0


def test_ties_read_the_mean_of_two_bins():
    costmap = np.ones((4, 2, 2))
    costmap[0], costmap[1] = 2.0, 6.0                       # a 45° move lies between bins 0 and 1
    path = planner.plan(costmap, (0, 0), (1, 1), objective="cost_distance")
    assert path.cells.tolist() == [[0, 0], [1, 1]] and path.cost == pytest.approx(math.sqrt(2) * 4.0)
    assert visited_costs(costmap, path.cells).tolist() == [4.0, 4.0]


def test_start_equal_to_goal_costs_the_cheapest_bin():
    costmap = np.stack([np.full((3, 3), v) for v in (5.0, 3.0, 7.0, 4.0)])
    assert planner.plan(costmap, (1, 1), (1, 1)).cost == 3.0
    assert planner.plan(costmap, (1, 1), (1, 1), objective="cost_distance").cost == 0.0


def test_a_cell_blocked_in_some_headings_is_passable_in_the_others():
    costmap = np.ones((8, 3, 3))
    costmap[:, 1, 1] = np.nan
    costmap[0, 1, 1] = 1.0                                   # the middle cell may be crossed along +x only
    assert planner.plan(costmap, (1, 0), (1, 2)).cost == 3.0
    assert planner.plan(costmap, (1, 2), (1, 0)).cells[1].tolist() != [1, 1]
    assert planner.plan(costmap, (1, 1), (1, 2)).found       # a start blocked only in some bins
    costmap[0, 1, 1] = np.nan
    with pytest.raises(planner.PlanningError, match=r"start \(1, 1\) is on a blocked cell: unknown \(NaN\) in every heading bin"):
        planner.plan(costmap, (1, 1), (0, 0))


@pytest.mark.parametrize("objective", ["cell_sum", "cost_distance"])
def test_cells_passable_only_in_bins_no_move_reads_are_no_path_without_warnings(objective):
    # K = 16: moves read the even bins only, so no move is passable and the cheapest entry a move
    # reads is inf (the queue's heuristic and bucket widths once came out NaN, with warnings)
    costmap = np.full((16, 5, 6), np.nan)
    costmap[1::2] = 2.0
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        for method in ("astar", "dijkstra"):
            path = planner.plan(costmap, (0, 0), (4, 5), objective=objective, method=method)
            assert not path.found and path.message.startswith("no path")
        assert not planner.plan_to_goal(costmap, [(0, 0), (2, 3)], (4, 5), objective=objective)[1].found
        assert planner.plan(costmap, (1, 1), (1, 1), objective=objective).cost == (2.0 if objective == "cell_sum"
                                                                                   else 0.0)


def test_bad_oriented_costmaps_are_clear_errors():
    costmap = np.ones((8, 3, 3))
    costmap[5, 2, 1] = 0.0
    with pytest.raises(planner.PlanningError, match=r"entries with cost <= 0 \(first at heading bin 5, row 2, col 1"):
        planner.plan(costmap, (0, 0), (2, 2))
    with pytest.raises(planner.PlanningError, match="2-D array"):
        planner.plan(np.ones((2, 2, 2, 2)), (0, 0), (1, 1))


def test_world_path_on_an_oriented_costmap_reports_the_charged_costs():
    costmap = np.random.default_rng(8).uniform(1.0, 10.0, size=(16, 20, 30))
    result = planner.plan_world(costmap, planner.GridGeometry(0.5), (0.2, 0.2), (14.8, 9.8))
    assert result.found and len(result.costs) == len(result.xy)
    assert result.costs.sum() == pytest.approx(result.cost, rel=1e-12)


# --- risk ---------------------------------------------------------------------------------

@pytest.mark.parametrize("shape", [(30, 40), (8, 30, 40)])
@pytest.mark.parametrize("objective", ["cell_sum", "cost_distance"])
def test_risk_plans_on_mean_plus_kappa_sigma(shape, objective):
    rng = np.random.default_rng(11)
    mean = rng.uniform(1.0, 5.0, size=shape)
    sigma = rng.uniform(0.0, 3.0, size=shape)
    goal = (shape[-2] - 1, shape[-1] - 1)
    for kappa in (0.5, 1.0, 2.0):
        risky = planner.plan(mean, (0, 0), goal, objective=objective, sigma=sigma, risk=kappa)
        assert risky.cost == planner.plan(mean + kappa * sigma, (0, 0), goal, objective=objective).cost
    assert planner.plan(mean, (0, 0), goal, objective=objective, sigma=sigma).cost == \
        planner.plan(mean, (0, 0), goal, objective=objective).cost


def test_a_larger_risk_never_raises_the_expected_sigma_of_the_path():
    rng = np.random.default_rng(12)
    mean = 1.0 + rng.random((60, 60))
    sigma = np.zeros_like(mean)
    sigma[10:50, 10:50] = 3.0                                 # the straight way is uncertain
    plain = planner.plan(mean, (30, 0), (30, 59), objective="cost_distance")
    careful = planner.plan(mean, (30, 0), (30, 59), objective="cost_distance", sigma=sigma, risk=1.0)
    assert path_cost(sigma, careful.cells, "cost_distance") < path_cost(sigma, plain.cells, "cost_distance")
    assert path_cost(mean, careful.cells, "cost_distance") > path_cost(mean, plain.cells, "cost_distance")


def test_unknown_sigma_follows_the_unknown_cell_policy():
    mean = np.ones((3, 5))
    sigma = np.zeros((3, 5))
    sigma[:, 2] = np.nan                                     # σ unknown across the middle column
    assert planner.plan(mean, (1, 0), (1, 4), sigma=sigma).found          # risk 0: σ unused
    assert not planner.plan(mean, (1, 0), (1, 4), sigma=sigma, risk=1.0).found
    path = planner.plan(mean, (1, 0), (1, 4), sigma=sigma, risk=1.0, unknown_cost=6.0)
    assert path.cost == 1 + 1 + 6 + 1 + 1
    mean[1, 0] = np.nan
    with pytest.raises(planner.PlanningError, match=r"start \(1, 0\) is on a blocked cell: unknown"):
        planner.plan(mean, (1, 0), (1, 4), sigma=sigma, risk=1.0)


@pytest.mark.parametrize("options, message", [
    ({"risk": 1.0}, "risk = 1 needs sigma"),
    ({"risk": -1.0, "sigma": np.ones((3, 3))}, "risk must be a finite number >= 0"),
    ({"risk": "high", "sigma": np.ones((3, 3))}, "risk must be a number"),
    ({"risk": 1.0, "sigma": np.ones((3, 4))}, r"sigma has shape \(3, 4\), the costmap \(3, 3\)"),
    ({"risk": 1.0, "sigma": -np.ones((3, 3))}, "sigma must be >= 0"),
])
def test_bad_risk_options_are_clear_errors(options, message):
    with pytest.raises(planner.PlanningError, match=message):
        planner.plan(np.ones((3, 3)), (0, 0), (2, 2), **options)


@pytest.mark.parametrize("method", ["astar", "dijkstra", "field"])
def test_a_path_may_come_back_through_its_start(method):
    """cell_sum charges the start in the first move's bin but a cell entered later in the bin of
    the move entering it: when facing the goal from the start is dear, stepping away and coming
    back in is cheaper (the start is a virtual node, the cell an ordinary one)."""
    from planner.fields import plan_to_goal

    costmap = np.full((8, 3, 3), np.nan)
    costmap[:, 1, 1] = costmap[:, 1, 2] = costmap[:, 2, 1] = 1.0  # start (1, 1), east (1, 2), goal (2, 1)
    costmap[2, 1, 1] = 30.0                                       # leaving the start towards +row is dear
    options = dict(objective="cell_sum", corner_cutting=False)
    expected = reference(costmap, (1, 1), (2, 1), **options)
    assert expected == 4.0                                        # east, back west, then up: 1 + 1 + 1 + 1
    if method == "field":
        path = plan_to_goal(costmap, [(1, 1)], (2, 1), **options)[0]
    else:
        path = planner.plan(costmap, (1, 1), (2, 1), method=method, **options)
    assert path.cost == expected
    assert path.cells.tolist() == [[1, 1], [1, 2], [1, 1], [2, 1]]
    assert path_cost(costmap, path.cells, "cell_sum") == expected
