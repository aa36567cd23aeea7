"""Failure-aware planning on a p_stuck layer (planner.failure): the chance constraint p_max, the
expected cost of failure λ·P/(1 − P), the probability of getting through, infeasible pairs."""

from __future__ import annotations

import itertools
import math

import numpy as np
import pytest
from skimage.graph import MCP, MCP_Geometric

import planner
from planner.fields import plan_to_goal
from planner.objectives import path_cost, visited_costs

REFERENCE = {"cell_sum": MCP, "cost_distance": MCP_Geometric}


def skimage_cost(costs, start, goal, objective):
    cumulative, _ = REFERENCE[objective](costs, fully_connected=True).find_costs([start], [goal])
    return float(cumulative[goal])


def transformed(costmap, p_stuck, p_max=None, failure_cost=0.0):
    """The costs the options mean, written out independently: inf where P > p_max, + λ·P/(1−P)."""
    with np.errstate(divide="ignore"):
        costs = costmap + failure_cost * p_stuck / (1.0 - p_stuck)
    if p_max is not None:
        costs = np.where(p_stuck > p_max, np.inf, costs)
    return costs


@pytest.mark.parametrize("objective", ["cell_sum", "cost_distance"])
@pytest.mark.parametrize("p_max, failure_cost", [(0.3, None), (None, 5.0), (0.5, 2.0)])
def test_the_options_plan_on_the_transformed_costs(objective, p_max, failure_cost):
    rng = np.random.default_rng(int(10 * (p_max or 0)) + int(failure_cost or 0))
    compared = 0
    for _ in range(8):
        costmap = rng.uniform(1.0, 10.0, size=(30, 40))
        p_stuck = rng.beta(0.6, 3.0, size=costmap.shape)
        start, goal = (0, 0), (29, 39)
        p_stuck[start] = p_stuck[goal] = 0.0
        expected = skimage_cost(transformed(costmap, p_stuck, p_max, failure_cost or 0.0), start, goal, objective)
        for method in ("astar", "dijkstra"):
            try:
                path = planner.plan(costmap, start, goal, objective=objective, method=method, p_stuck=p_stuck,
                                    p_max=p_max, failure_cost=failure_cost)
            except planner.PlanningError as error:
                assert math.isinf(expected) and "infeasible under p_max" in str(error)
                continue
            compared += 1
            assert path.cost == pytest.approx(expected, rel=1e-9)
            p = visited_costs(p_stuck, path.cells)
            assert path.p_through == pytest.approx(np.prod(1.0 - p), rel=1e-12) and path.p_unknown == 0
            if p_max is not None:
                assert p.max() <= p_max
    assert compared >= 8


def cheapest_simple_path(costs: np.ndarray, cells: list[tuple[int, int]], objective: str) -> float:
    """The least cost over every simple 8-connected path from (0, 0) to (2, 2) (brute force)."""
    best = math.inf

    def extend(path: list[tuple[int, int]]) -> None:
        nonlocal best
        if path[-1] == (2, 2):
            best = min(best, path_cost(costs, np.array(path), objective))
            return
        for cell in cells:
            if cell not in path and max(abs(cell[0] - path[-1][0]), abs(cell[1] - path[-1][1])) == 1:
                extend(path + [cell])

    extend([(0, 0)])
    return best


@pytest.mark.parametrize("objective", ["cell_sum", "cost_distance"])
def test_brute_force_over_every_path_of_tiny_oriented_grids(objective):
    """Every simple path of a 3 × 3 oriented grid: the cheapest one all of whose read entries
    (the objective's reading rule) have P <= p_max is the planner's, with its p_through."""
    rng = np.random.default_rng(7)
    cells = list(itertools.product(range(3), range(3)))
    for trial in range(6):
        costmap = rng.uniform(1.0, 10.0, size=(8, 3, 3))
        p_stuck = rng.uniform(0.0, 0.6, size=(8, 3, 3))
        p_max, lam = 0.4, 3.0
        best = cheapest_simple_path(transformed(costmap, p_stuck, p_max, lam), cells, objective)
        try:
            path = planner.plan(costmap, (0, 0), (2, 2), objective=objective, p_stuck=p_stuck, p_max=p_max,
                                failure_cost=lam)
        except planner.PlanningError as error:
            assert math.isinf(best), f"trial {trial}: {error}"
            continue
        assert path.cost == pytest.approx(best, rel=1e-12)
        assert path.p_through == pytest.approx(np.prod(1.0 - visited_costs(p_stuck, path.cells)), rel=1e-12)
        assert path.p_through >= (1.0 - p_max) ** len(path.cells)


def test_a_pair_the_constraint_makes_infeasible_is_an_error_never_a_path():
    costmap = np.ones((5, 7))
    p_stuck = np.zeros((5, 7))
    p_stuck[:, 3] = 0.5                                        # a risky wall across the map
    free = planner.plan(costmap, (2, 0), (2, 6), p_stuck=p_stuck)
    assert free.found and free.p_through == pytest.approx(0.5)  # one risky cell crossed
    assert planner.plan(costmap, (2, 0), (2, 6), p_stuck=p_stuck, p_max=0.5).found
    for method in ("astar", "dijkstra"):
        with pytest.raises(planner.PlanningError, match=r"infeasible under p_max = 0.4"):
            planner.plan(costmap, (2, 0), (2, 6), p_stuck=p_stuck, p_max=0.4, method=method)
    with pytest.raises(planner.PlanningError, match=r"infeasible under p_max = 0.4"):
        plan_to_goal(costmap, [(2, 0)], (2, 6), p_stuck=p_stuck, p_max=0.4)
    with pytest.raises(planner.PlanningError, match=r"goal \(2, 3\) is on a blocked cell: infeasible under p_max"):
        planner.plan(costmap, (2, 0), (2, 3), p_stuck=p_stuck, p_max=0.4)
    # no path even without the constraint: the usual "no path", not an infeasibility
    costmap[:, 3] = np.nan
    path = planner.plan(costmap, (2, 0), (2, 6), p_stuck=p_stuck, p_max=0.4)
    assert not path.found and "no path" in path.message


def test_unknown_p_follows_the_unknown_cell_policy():
    costmap = np.ones((3, 5))
    p_stuck = np.zeros((3, 5))
    p_stuck[:, 2] = np.nan
    alone = planner.plan(costmap, (1, 0), (1, 4), p_stuck=p_stuck)   # no option: P only reported
    assert alone.cost == 5.0 and alone.p_through == 1.0 and alone.p_unknown == 1
    assert not planner.plan(costmap, (1, 0), (1, 4), p_stuck=p_stuck, p_max=0.9).found
    priced = planner.plan(costmap, (1, 0), (1, 4), p_stuck=p_stuck, failure_cost=1.0, unknown_cost=6.0)
    assert priced.cost == 1 + 1 + 6 + 1 + 1 and priced.p_unknown == 1
    # certain failure (P = 1) is blocked under a price
    p_stuck[:, 2] = 1.0
    assert not planner.plan(costmap, (1, 0), (1, 4), p_stuck=p_stuck, failure_cost=1.0).found


def test_oriented_layers_constrain_each_heading():
    costmap = np.ones((8, 3, 3))
    p_stuck = np.zeros((8, 3, 3))
    p_stuck[0, 1, 1] = 0.9                                     # the middle cell: risky heading +x only
    east = planner.plan(costmap, (1, 0), (1, 2), p_stuck=p_stuck, p_max=0.5)
    assert [1, 1] not in east.cells.tolist() and east.p_through == 1.0
    west = planner.plan(costmap, (1, 2), (1, 0), p_stuck=p_stuck, p_max=0.5)
    assert west.cells.tolist() == [[1, 2], [1, 1], [1, 0]]


def test_a_heading_free_layer_holds_for_every_bin_of_an_oriented_costmap():
    rng = np.random.default_rng(5)
    costmap = 1.0 + rng.random((8, 6, 7))
    p_cells = rng.random((6, 7)) * 0.6
    every_bin = planner.plan(costmap, (0, 0), (5, 6), p_stuck=np.broadcast_to(p_cells, costmap.shape), p_max=0.5)
    for layer in (p_cells, p_cells[None]):
        free = planner.plan(costmap, (0, 0), (5, 6), p_stuck=layer, p_max=0.5)
        assert free.cells.tolist() == every_bin.cells.tolist() and free.cost == every_bin.cost
    with pytest.raises(planner.PlanningError, match="must match"):
        planner.plan(costmap, (0, 0), (5, 6), p_stuck=p_cells[:5], p_max=0.5)


def test_world_plans_and_ompl_take_the_layer():
    costmap = np.ones((40, 40))
    p_stuck = np.zeros((40, 40))
    p_stuck[10:30, 10:30] = 0.8
    world = planner.plan_world(costmap, planner.GridGeometry(0.5), (0.2, 0.2), (19.8, 19.8), p_stuck=p_stuck,
                               p_max=0.5)
    assert world.found and world.path.p_through == 1.0
    path = planner.plan(costmap, (0, 0), (39, 39), method="ompl:rrtstar", p_stuck=p_stuck, p_max=0.5,
                        time_limit=20.0, seed=3)  # an upper bound: OMPL stops at the grid optimum
    assert path.found and path.p_through == 1.0
    assert (p_stuck[path.cells[:, 0], path.cells[:, 1]] <= 0.5).all()
    crossing = planner.plan(costmap, (0, 0), (39, 39), method="ompl:rrtstar", p_stuck=p_stuck, time_limit=20.0)
    assert crossing.found and crossing.p_through == pytest.approx(
        np.prod(1.0 - p_stuck[crossing.cells[:, 0], crossing.cells[:, 1]]))


@pytest.mark.parametrize("options, message", [
    ({"p_max": 0.5}, "p_max and failure_cost need p_stuck"),
    ({"p_stuck": np.zeros((3, 4)), "p_max": 0.5}, r"p_stuck has shape \(3, 4\), the costmap \(3, 3\)"),
    ({"p_stuck": np.full((3, 3), 1.5)}, r"probabilities in \[0, 1\]"),
    ({"p_stuck": np.zeros((3, 3)), "p_max": 2.0}, r"p_max must be a probability in \[0, 1\]"),
    ({"p_stuck": np.zeros((3, 3)), "failure_cost": -1.0}, "failure_cost must be a finite number >= 0"),
    ({"p_stuck": np.zeros((3, 3)), "failure_cost": "much"}, "failure_cost must be a number"),
])
def test_bad_failure_options_are_clear_errors(options, message):
    with pytest.raises(planner.PlanningError, match=message):
        planner.plan(np.ones((3, 3)), (0, 0), (2, 2), **options)
