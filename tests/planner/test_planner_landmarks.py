"""Landmark (ALT) heuristics on kept grids (planner/landmarks.py): exact against the search
without them and against scikit-image, consistent, built only from a kept grid's second plan."""

from __future__ import annotations

import itertools

import numpy as np
import pytest

import planner
from planner import landmarks
from planner.grid import prepare
from planner.methods.grid_search import ASTAR, BIDIRECTIONAL, grid_search
from planner.objectives import get_objective, path_cost
from planner.options import PlanOptions
from planner.planning import plan_prepared, prepared
from planner.synthetic import open_costmap, random_costmap


def maze(size: int, seed: int) -> np.ndarray:
    """Unit costs with NaN walls: every other row a wall with a few gaps."""
    rng = np.random.default_rng(seed)
    costs = np.ones((size, size))
    for row in range(2, size - 1, 4):
        costs[row, :] = np.nan
        costs[row, rng.choice(size, 3, replace=False)] = 1.0
    return costs


def maps() -> dict[str, np.ndarray]:
    rng = np.random.default_rng(3)
    spread = rng.uniform(1.0, 9.0, (40, 50))
    spread[rng.random(spread.shape) < 0.15] = np.inf
    lethal = rng.uniform(1.0, 20.0, (30, 30))
    lethal[rng.random(lethal.shape) < 0.1] = np.nan
    return {"random": random_costmap(48, seed=1), "open": open_costmap(48, seed=2), "maze": maze(41, 4),
            "blocked": spread, "unknown_lethal": lethal}


def pairs(grid, count: int, seed: int) -> list[tuple[tuple[int, int], tuple[int, int]]]:
    free = np.argwhere(~grid.blocked_mask())
    rng = np.random.default_rng(seed)
    picks = free[rng.integers(0, len(free), (count, 2))]
    return [(tuple(map(int, a)), tuple(map(int, b))) for a, b in picks]


@pytest.mark.parametrize("objective, connectivity, corner_cutting",
                         [("cell_sum", 8, True), ("cost_distance", 8, True), ("cell_sum", 4, True),
                          ("cost_distance", 8, False), ("cell_sum", 8, False)])
def test_landmark_searches_find_the_optimum_of_the_search_without(objective, connectivity, corner_cutting):
    spec = get_objective(objective)
    for name, costs in maps().items():
        grid = prepare(costs, unknown_cost=5.0 if name == "unknown_lethal" else None,
                       lethal=15.0 if name == "unknown_lethal" else None)
        table = landmarks.build(grid, spec, connectivity, corner_cutting, count=4)
        assert table is not None and table.count >= 2
        for start, goal in pairs(grid, 25, seed=len(name)):
            plain = grid_search(grid, start, goal, spec, connectivity, corner_cutting)
            for mode in (BIDIRECTIONAL, ASTAR):
                marked = grid_search(grid, start, goal, spec, connectivity, corner_cutting, mode, landmarks=table)
                assert marked.found == plain.found, (name, start, goal, mode)
                if plain.found:
                    assert marked.cost == pytest.approx(plain.cost, rel=1e-9), (name, start, goal, mode)
                    again = path_cost(grid.padded()[1:-1, 1:-1], marked.cells, objective)  # the rules applied
                    assert again == pytest.approx(plain.cost, rel=1e-9)
                    steps = np.abs(np.diff(marked.cells, axis=0))
                    assert steps.max() <= 1 and (connectivity == 8 or steps.sum(axis=1).max() == 1)


def test_landmarks_match_scikit_image_and_expand_fewer_cells():
    from skimage.graph import MCP

    costs = random_costmap(96, seed=5)
    grid = prepare(costs)
    spec = get_objective("cell_sum")
    table = landmarks.build(grid, spec, 8, True)
    assert table is not None and table.count == landmarks.MAX_LANDMARKS
    fewer = 0
    for start, goal in pairs(grid, 12, seed=9):
        mcp = MCP(costs, fully_connected=True)
        cumulative, _ = mcp.find_costs([start], [goal])
        marked = grid_search(grid, start, goal, spec, 8, True, landmarks=table)
        plain = grid_search(grid, start, goal, spec, 8, True)
        assert marked.cost == pytest.approx(cumulative[goal], rel=1e-9)
        fewer += marked.expanded < plain.expanded
    assert fewer >= 9  # the point of the landmarks: most plans expand fewer cells


@pytest.mark.parametrize("objective", ["cell_sum", "cost_distance"])
def test_the_landmark_bound_is_consistent_on_every_move(objective):
    """h(u) ≤ w(u, v) + h(v) for every move, h(goal) = 0: the best landmark's scaled float32
    values and the half costs, as the kernel forms the bound."""
    costs = random_costmap(30, seed=7)
    costs[5:20, 12] = np.inf
    grid = prepare(costs)
    spec = get_objective(objective)
    table = landmarks.build(grid, spec, 8, True, count=6)
    assert table is not None
    values = table.values.astype(np.float64).reshape(table.count, grid.cell_count).T
    half = np.zeros(grid.cell_count) if spec.geometric else 0.5 * grid.cost.astype(np.float64)
    goal = grid.index((29, 29))
    finite = np.isfinite(values) & np.isfinite(values[goal])
    phi = np.where(finite, np.abs(values[goal] - np.where(finite, values, 0.0)), 0.0).max(axis=1)
    bound = phi + half[goal] - half  # a lower bound on d(v, goal) for every cell v
    assert bound[goal] == 0.0
    worst = np.inf
    for u in np.flatnonzero(np.isfinite(costs).reshape(-1)):
        ur, uc = divmod(int(u), grid.width)
        for dr, dc in itertools.product((-1, 0, 1), repeat=2):
            vr, vc = ur + dr, uc + dc
            if (dr, dc) == (0, 0) or not (0 <= vr < 30 and 0 <= vc < 30) or not np.isfinite(costs[vr, vc]):
                continue
            w = np.hypot(dr, dc) * 0.5 * (costs[ur, uc] + costs[vr, vc]) if spec.geometric else costs[vr, vc]
            worst = min(worst, w + bound[vr * grid.width + vc] - bound[u])
    assert worst >= 0.0


def test_a_kept_grid_builds_its_landmarks_from_its_second_plan_and_plans_the_same(monkeypatch):
    monkeypatch.setattr(landmarks, "MIN_CELLS", 0)  # a small grid, built as a large one
    costs = random_costmap(64, seed=11)
    options = PlanOptions()
    grid = prepared(costs, options=options)
    spec = get_objective("cell_sum")
    first = plan_prepared(grid, (0, 0), (63, 63), options)
    slot = grid.landmarks
    assert slot.nbytes == 0 and not slot._builders  # one plan: nothing built, nothing started
    plan_prepared(grid, (5, 60), (60, 5), options)
    slot.wait(60)
    table = slot.for_plan(grid, spec, 8, True)
    assert table is not None and table.count == landmarks.MAX_LANDMARKS
    assert slot.nbytes == table.nbytes == 64 * 64 * 8 * 4 + table.cells.nbytes
    again = plan_prepared(grid, (0, 0), (63, 63), options)
    assert again.cost == pytest.approx(first.cost, rel=1e-9) and again.expanded < first.expanded
    # a one-off plan (planner.plan) prepares a grid of its own: it never builds landmarks
    assert planner.plan(costs, (0, 0), (63, 63)).cost == pytest.approx(first.cost, rel=1e-9)


def test_no_landmarks_for_oriented_small_narrow_or_oversized_grids():
    spec = get_objective("cost_distance")
    oriented = prepare(np.ones((8, 6, 6)))
    assert landmarks.build(oriented, spec, 8, True) is None
    assert landmarks.landmark_count(4096 * 4096) == 0
    assert landmarks.landmark_count(2048 * 2048) == 2
    assert landmarks.landmark_count(512 * 512) == landmarks.MAX_LANDMARKS
    for costs in (np.ones((8, 6, 6)), open_costmap(64, seed=3)):  # oriented; narrow costs (mostly 1)
        grid = prepared(costs)
        for _ in range(3):
            plan_prepared(grid, (0, 0), (5, 5), PlanOptions())
        assert not grid.landmarks._builders and not landmarks.pays(grid)
    assert not landmarks.pays(prepare(random_costmap(64, seed=1)))  # below MIN_CELLS
    assert landmarks.pays(prepare(random_costmap(256, seed=1)))


def test_the_grid_cache_counts_landmarks_once_built_and_drops_what_no_longer_fits(monkeypatch):
    monkeypatch.setattr(landmarks, "MIN_CELLS", 0)  # a small grid, built as a large one
    from planner.grid_cache import GridCache

    costs = [random_costmap(64, seed=seed) for seed in (1, 2)]
    options = PlanOptions()
    table_bytes = 64 * 64 * 8 * 4
    cache = GridCache(max_bytes=costs[0].nbytes + table_bytes + 1024)  # one grid with landmarks, or two without
    grids = [cache.get(index, lambda index=index: prepared(costs[index], options=options)) for index in (0, 1)]
    assert len(cache) == 2
    for pair in (((0, 0), (63, 63)), ((0, 63), (63, 0))):
        plan_prepared(grids[1], *pair, options)
    grids[1].landmarks.wait(60)
    assert grids[1].landmarks.nbytes > table_bytes
    assert cache.get(1, lambda: pytest.fail("kept")) is grids[1]  # the hit counts its landmarks:
    assert len(cache) == 1 and cache.get(0, lambda: grids[0]) is grids[0]  # the older grid dropped
