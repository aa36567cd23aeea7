"""Cost-to-go fields (planner.fields): every start's path walked down the goal's field is the
optimum a search finds, the field is computed lazily and kept in a bounded cache."""

from __future__ import annotations

import itertools
import math
from concurrent.futures import ThreadPoolExecutor

import numpy as np
import pytest

import planner
from planner.fields import CostToGo, FieldCache, costmap_digest, plan_to_goal
from planner.grid import prepare
from planner.objectives import get_objective, path_cost


def random_case(rng, oriented: bool, shape=(25, 35)):
    costmap = rng.uniform(1.0, 10.0, size=((8,) if oriented else ()) + shape)
    costmap[..., rng.random(shape) < 0.12] = np.nan
    costmap[rng.random(costmap.shape) < 0.05] = 60.0
    goal = (int(rng.integers(shape[0])), int(rng.integers(shape[1])))
    costmap[..., goal[0], goal[1]] = 2.0
    starts = [(int(r), int(c)) for r, c in zip(rng.integers(0, shape[0], 40), rng.integers(0, shape[1], 40))]
    passable = ~(np.isnan(costmap) | (costmap >= 50.0))
    starts = [s for s in starts if passable[..., s[0], s[1]].any()]
    return costmap, goal, starts


@pytest.mark.parametrize("oriented", [False, True])
@pytest.mark.parametrize("objective", ["cell_sum", "cost_distance"])
def test_every_start_gets_the_searched_optimum(oriented, objective):
    rng = np.random.default_rng(3 + oriented + 2 * len(objective))
    checked = 0
    for connectivity, corner_cutting, unknown_cost in itertools.product((4, 8), (True, False), (None, 4.5)):
        costmap, goal, starts = random_case(rng, oriented)
        options = dict(objective=objective, connectivity=connectivity, corner_cutting=corner_cutting,
                       unknown_cost=unknown_cost, lethal=50.0)
        walked = plan_to_goal(costmap, starts, goal, **options)
        for start, path in zip(starts, walked):
            searched = planner.plan(costmap, start, goal, method="dijkstra", **options)
            assert path.found == searched.found, (start, path.message, searched.message)
            assert path.cost_to_go == "computed"
            if not path.found:
                assert "no path" in path.message and path.cells.shape == (0, 2)
                continue
            checked += 1
            assert path.cost == pytest.approx(searched.cost, rel=1e-9)
            filled = costmap if unknown_cost is None else np.where(np.isnan(costmap), unknown_cost, costmap)
            assert path_cost(filled, path.cells, objective) == pytest.approx(path.cost, rel=1e-9)
            assert tuple(path.cells[0]) == start and tuple(path.cells[-1]) == goal
            assert np.abs(np.diff(path.cells, axis=0)).max(initial=0) <= 1
    assert checked > 150


def test_a_cached_goal_answers_a_reached_start_without_expanding_and_extends_for_others():
    costmap = np.random.default_rng(0).uniform(1.0, 10.0, size=(120, 120))
    goal = (60, 60)
    cache = FieldCache()
    near, far = (55, 58), (0, 0)
    first = plan_to_goal(costmap, [near], goal, cache=cache, costmap_key="map")[0]
    assert first.cost_to_go == "computed" and 0 < first.expanded < costmap.size / 4  # lazy: a small ball
    again = plan_to_goal(costmap, [near], goal, cache=cache, costmap_key="map")[0]
    assert again.cost_to_go == "cached" and again.expanded == 0 and again.cost == first.cost
    farther = plan_to_goal(costmap, [far], goal, cache=cache, costmap_key="map")[0]
    assert farther.cost_to_go == "cached" and farther.expanded > 0
    assert farther.cost == pytest.approx(planner.plan(costmap, far, goal).cost, rel=1e-12)
    assert cache.hits == 2 and cache.misses == 1 and len(cache) == 1
    # another key, goal or option is another field
    plan_to_goal(costmap, [near], goal, objective="cost_distance", cache=cache, costmap_key="map")
    plan_to_goal(costmap, [near], (10, 10), cache=cache, costmap_key="map")
    plan_to_goal(costmap * 2, [near], goal, cache=cache, costmap_key="map, doubled")
    assert cache.misses == 4 and len(cache) == 4


def test_a_complete_field_keeps_nine_bytes_a_cell_and_its_costs():
    costmap = np.random.default_rng(1).uniform(1.0, 5.0, size=(40, 50))
    costmap[20, 5:45] = np.nan
    field = CostToGo(prepare(costmap), (0, 0), get_objective("cell_sum"), 8, True)
    costs = field.costs()
    assert field.complete and field.nbytes == costmap.size * 9
    # cell_sum: a plan from a cell adds its own cost to the cost of its moves
    for start in ((39, 49), (10, 10), (25, 0)):
        assert costs[start] + costmap[start] == pytest.approx(planner.plan(costmap, start, (0, 0)).cost, rel=1e-12)
        assert field.plan(start).expanded == 0
    assert math.isinf(costs[20, 10])                       # a blocked cell cannot reach the goal


def test_the_cache_is_bounded_by_bytes_least_recently_used_first():
    costmap = np.ones((64, 64))
    corner = (63, 63)
    goals = ((0, 0), (0, 1), (0, 2))
    sizes = []  # each field's bytes once it has answered the corner (its open list grows with the search)
    for goal in goals:
        field = CostToGo(prepare(costmap), goal, get_objective("cell_sum"), 8, True)
        field.plan(corner)
        sizes.append(field.nbytes)
    cache = FieldCache(max_bytes=2 * max(sizes))
    assert sum(sizes) > cache.max_bytes  # the three cannot all stay
    for goal in goals:
        plan_to_goal(costmap, [corner], goal, cache=cache, costmap_key="ones")
    assert len(cache) == 2 and cache.nbytes <= cache.max_bytes
    assert plan_to_goal(costmap, [corner], (0, 0), cache=cache, costmap_key="ones")[0].cost_to_go == "computed"


def test_unreachable_starts_time_limits_and_bad_requests():
    costmap = np.ones((30, 30))
    costmap[:, 15] = np.nan
    paths = plan_to_goal(costmap, [(0, 0), (0, 29)], (29, 29))
    assert not paths[0].found and "no path" in paths[0].message
    assert paths[1].found and paths[1].cost == 30.0
    big = np.random.default_rng(2).uniform(1.0, 10.0, size=(1200, 1200))
    limited = plan_to_goal(big, [(0, 0)], (1199, 1199), time_limit=0.002)[0]
    assert not limited.found and "time limit" in limited.message
    with pytest.raises(planner.PlanningError, match="costmap's key"):
        plan_to_goal(costmap, [(0, 0)], (29, 29), cache=FieldCache())
    with pytest.raises(planner.PlanningError, match=r"start \(0, 15\) is on a blocked cell"):
        plan_to_goal(costmap, [(0, 0), (0, 15)], (29, 29))
    with pytest.raises(planner.PlanningError, match="time_limit must be positive"):
        plan_to_goal(costmap, [(0, 0)], (29, 29), time_limit=-1)


def test_concurrent_requests_share_one_field():
    costmap = np.random.default_rng(4).uniform(1.0, 10.0, size=(150, 150))
    goal = (75, 75)
    starts = [(int(r), int(c)) for r, c in np.random.default_rng(5).integers(0, 150, size=(24, 2))]
    cache = FieldCache()
    key = costmap_digest(costmap)
    with ThreadPoolExecutor(max_workers=4) as pool:
        answers = list(pool.map(lambda s: plan_to_goal(costmap, [s], goal, cache=cache, costmap_key=key)[0], starts))
    assert len(cache) == 1
    for start, path in zip(starts, answers):
        assert path.cost == pytest.approx(planner.plan(costmap, start, goal).cost, rel=1e-12)


def test_costmap_digest_follows_content():
    a = np.arange(12.0).reshape(3, 4)
    assert costmap_digest(a) == costmap_digest(a.copy()) != costmap_digest(a.astype(np.float32))
    assert costmap_digest(a, None) != costmap_digest(a, a)
