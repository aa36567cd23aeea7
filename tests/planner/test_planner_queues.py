"""The search kernel's two open lists, Dinitz buckets and heaps: the same optimum in every mode,
and the choice between them made from the costs (planner.problem.GridProblem.queue)."""

from __future__ import annotations

import numpy as np
import pytest
from skimage.graph import MCP, MCP_Geometric

from planner import search_rules
from planner.buffers import SearchState
from planner.grid import prepare
from planner.methods.grid_search import grid_search
from planner.objectives import get_objective
from planner.problem import (ALPHA_MAX, ALPHA_MIN, HEURISTIC_SAFETY, LONG_PLAN, MAX_RING, QUANTILE, GridProblem,
                             alpha)
from planner.synthetic import open_costmap, random_costmap

MODES = ("astar", "unidirectional_astar", "dijkstra", "bidirectional_dijkstra")


def both_queues(grid, start, goal, objective, connectivity=8, corner_cutting=True, time_limit=None, modes=MODES):
    """The same searches on buckets and on heaps."""
    spec = get_objective(objective)
    return [grid_search(grid, start, goal, spec, connectivity, corner_cutting, mode, time_limit, buckets)
            for mode in modes for buckets in (True, False)]


@pytest.mark.parametrize("objective", ["cell_sum", "cost_distance"])
@pytest.mark.parametrize("connectivity", [4, 8])
def test_buckets_find_the_heaps_and_scikit_images_optimum(objective, connectivity):
    rng = np.random.default_rng(connectivity + len(objective))
    for _ in range(4):
        shape = tuple(int(v) for v in rng.integers(20, 50, size=2))
        costmap = rng.uniform(1.0, 10.0, size=shape)
        costmap[rng.random(shape) < 0.1] = np.inf
        start, goal = (0, 0), (shape[0] - 1, shape[1] - 1)
        costmap[start] = costmap[goal] = 2.0
        grid = prepare(costmap)
        assert GridProblem(grid, get_objective(objective), connectivity, True).queue(True).delta > 0
        mcp = (MCP_Geometric if objective == "cost_distance" else MCP)(costmap, fully_connected=connectivity == 8)
        expected = float(mcp.find_costs([start], [goal])[0][goal])
        for path in both_queues(grid, start, goal, objective, connectivity):
            if np.isinf(expected):
                assert not path.found
            else:
                assert path.cost == pytest.approx(expected, rel=1e-9)


@pytest.mark.parametrize("objective", ["cell_sum", "cost_distance"])
def test_buckets_plan_oriented_costmaps_with_unknown_cells_like_heaps(objective):
    rng = np.random.default_rng(5)
    costmap = rng.uniform(1.0, 10.0, size=(8, 30, 40))
    costmap[:, rng.random((30, 40)) < 0.1] = np.nan
    costmap[:, 0, 0] = costmap[:, 29, 39] = 3.0
    for options in ({}, {"unknown_cost": 30.0}, {"lethal": 9.0}):
        paths = both_queues(prepare(costmap, **options), (0, 0), (29, 39), objective, corner_cutting=False)
        assert all(p.found for p in paths)
        assert [p.cost for p in paths] == pytest.approx([paths[1].cost] * len(paths), rel=1e-9)


def test_a_search_resumed_over_budget_chunks_on_buckets_is_exact():
    # a time limit makes the kernel stop every BUDGET_CHUNK expansions and resume on its state
    costmap = random_costmap(600, seed=2)[:, :480]
    paths = both_queues(prepare(costmap), (0, 0), (599, 479), "cell_sum", time_limit=600.0, modes=("dijkstra",))
    assert max(p.expanded for p in paths) > 2**18
    assert [p.cost for p in paths] == pytest.approx([paths[1].cost] * len(paths), rel=1e-9)


@pytest.mark.parametrize("buckets", [True, False])
def test_open_lists_grown_from_a_few_entries_keep_the_optimum(buckets):
    # the kernel stops (FULL) before an expansion whose entries might not fit, its driver grows
    # the arrays and goes on: from 8 entries a side, grown many times, the same optimum as a
    # search that never had to grow them
    grid = prepare(random_costmap(90, seed=4))
    problem = GridProblem(grid, get_objective("cost_distance"), 8, True)
    queue = problem.queue(True, buckets, 89)
    assert (queue.delta > 0) == buckets
    n = grid.cell_count
    costs, sizes = [], []
    for entries in (8, 4 * n):
        state = SearchState(2 * n)
        state.hnode, state.hkey = np.empty(2 * entries, np.int32), np.empty(2 * entries)
        state.begin()
        best = np.array([np.inf, -1.0, 0.0])
        cells = problem.drive(state, search_rules.BOTH, 0, n - 1, True, best, 1 << 62, queue, 0.5, 0.5)
        assert state.info[0, search_rules.STATUS] == search_rules.FOUND and cells[-1].tolist() == [89, 89]
        costs.append(best[0])
        sizes.append(state.hnode.size)
    assert sizes[0] >= 16 * 8 and sizes[1] == 8 * n  # grown at least 3 times; never
    assert costs[0] == pytest.approx(costs[1], rel=1e-12)


def test_the_queue_follows_the_costs():
    cell_sum = get_objective("cell_sum")
    open_map = GridProblem(prepare(open_costmap(128)), cell_sum, 8, True)
    random_map = GridProblem(prepare(random_costmap(128)), cell_sum, 8, True)
    # open terrain: A* keeps its full heuristic on heaps; Dijkstra takes buckets of ~c_min
    assert open_map.queue(True).delta == 0 and open_map.queue(True).h_scale == open_map.heuristic_scale
    assert open_map.queue(False).delta == pytest.approx(1.0, rel=1e-5)
    # spread costs: A* on buckets with α = c_min / (sampled 10 % quantile) of the heuristic
    # (within [0.5, 0.8]: in [1, 10) about 0.53) and buckets of the rest
    spread = random_map.queue(True)
    share = random_map.grid.min_cost / random_map.grid.quantile(QUANTILE)
    assert ALPHA_MIN < share < ALPHA_MAX and alpha(random_map.grid) == share
    assert spread.h_scale == pytest.approx(share * random_map.heuristic_scale)
    assert spread.delta == pytest.approx((1 - share) * random_map.grid.min_cost, rel=1e-5)
    assert spread.ring & (spread.ring - 1) == 0 and spread.ring * spread.delta > 2 * random_map.grid.max_cost
    assert random_map.queue(True, buckets=False).delta == 0
    # narrow costs (none at c_min, none at twice it): heaps and the full heuristic, as on open terrain
    narrow = GridProblem(prepare(random_costmap(128, low=1.0, high=1.5)), cell_sum, 8, True)
    assert narrow.queue(True).delta == 0 and narrow.queue(True).h_scale == narrow.heuristic_scale
    # ... unless the plan is long: buckets; open terrain keeps the heaps however long the plan
    assert narrow.queue(True, reach=LONG_PLAN - 1).delta == 0 and narrow.queue(True, reach=LONG_PLAN).delta > 0
    assert open_map.queue(True, reach=10 * LONG_PLAN).delta == 0
    # spread costs whose cheap cells sit near c_min: buckets, the heuristic at ALPHA_MAX
    rng = np.random.default_rng(0)
    cheap_and_dear = np.where(rng.random((128, 128)) < 0.45, rng.uniform(1.0, 1.1, (128, 128)),
                              rng.uniform(2.5, 10.0, (128, 128))).astype(np.float32)
    near = GridProblem(prepare(cheap_and_dear), cell_sum, 8, True)
    assert near.queue(True).h_scale == pytest.approx(ALPHA_MAX * near.heuristic_scale)
    # and a few very dear cells: ALPHA_MAX's narrow buckets would need a ring over MAX_RING,
    # half the heuristic's fit
    dear = cheap_and_dear.copy()
    dear[::40, ::40] = 300.0
    ring_fit = GridProblem(prepare(dear), cell_sum, 8, True).queue(True)
    assert ring_fit.delta > 0 and ring_fit.h_scale == pytest.approx(ALPHA_MIN * prepare(dear).min_cost * HEURISTIC_SAFETY)
    # costs over five decades would need a ring too large: heaps
    wide = GridProblem(prepare(np.geomspace(1e-2, 1e3, 400).reshape(20, 20)), cell_sum, 8, True)
    assert wide.grid.max_cost / wide.grid.min_cost > MAX_RING and wide.queue(False).delta == 0


def test_a_long_plan_on_narrow_costs_takes_buckets_and_the_heaps_optimum():
    costmap = random_costmap(LONG_PLAN + 8, seed=3, low=1.0, high=1.5)[:, :40].astype(np.float32)
    goal = (LONG_PLAN + 7, 39)
    grid = prepare(costmap)
    spec = get_objective("cell_sum")
    assert GridProblem(grid, spec, 8, True).queue(True, reach=goal[0]).delta > 0
    on_buckets, on_heaps = (grid_search(grid, (0, 0), goal, spec, 8, True, buckets=buckets) for buckets in (True, False))
    assert on_buckets.cost == pytest.approx(on_heaps.cost, rel=1e-9)


@pytest.mark.parametrize("low, high", [(1, 2), (1, 10), (0.5, 600), (1e-3, 1)])
def test_buckets_and_heaps_agree_whatever_the_cost_spread(low, high):
    # narrow spreads (A* on heaps), wide ones (A* on heaps, Dijkstra on a ring of thousands of
    # buckets), oriented or not, unknown cells blocked or priced, every mode and move rule
    rng = np.random.default_rng(int(high))
    for trial in range(8):
        oriented = trial % 2 == 0
        shape = tuple(int(v) for v in rng.integers(2, 30, size=2))
        costmap = rng.uniform(low, high, size=((8,) if oriented else ()) + shape)
        costmap[..., rng.random(shape) < 0.15] = np.nan
        start, goal = (tuple(int(v) for v in rng.integers(0, shape)) for _ in range(2))
        costmap[..., start[0], start[1]] = costmap[..., goal[0], goal[1]] = low
        grid = prepare(costmap, unknown_cost=2 * high if trial % 4 < 2 else None)
        for objective in ("cell_sum", "cost_distance"):
            for connectivity in (4, 8):
                paths = both_queues(grid, start, goal, objective, connectivity, corner_cutting=trial % 3 == 0)
                for on_buckets, on_heaps in zip(paths[::2], paths[1::2]):
                    assert on_buckets.found == on_heaps.found
                    if on_heaps.found:
                        assert on_buckets.cost == pytest.approx(on_heaps.cost, rel=1e-9)
