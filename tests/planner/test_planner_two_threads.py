"""Bidirectional A* with its two sides on two threads (planner.two_threads): the same optimum as one
thread and as scikit-image, while each side reads the other's labels as they are written; the
time limit, no path, the pool grown from a few entries, and where it is used."""

from __future__ import annotations

import numpy as np
import pytest
from skimage.graph import MCP, MCP_Geometric

import planner
from planner import search_rules, two_threads
from planner.buffers import SearchState
from planner.grid import prepare
from planner.methods import grid_search as grid_search_module
from planner.methods.grid_search import grid_search
from planner.objectives import get_objective, path_cost
from planner.problem import GridProblem
from planner.synthetic import random_costmap, smooth_costmap

REFERENCE = {"cell_sum": MCP, "cost_distance": MCP_Geometric}


def reference_cost(costmap, start, goal, objective, connectivity):
    """scikit-image's optimum (blocked cells as +inf)."""
    blocked = np.where(np.isfinite(costmap), costmap, np.inf)
    cumulative, _ = REFERENCE[objective](blocked, fully_connected=connectivity == 8).find_costs([start], [goal])
    return float(cumulative[goal])


@pytest.mark.parametrize("objective", ["cell_sum", "cost_distance"])
@pytest.mark.parametrize("connectivity", [4, 8])
def test_two_threads_find_scikit_images_and_one_threads_optimum(objective, connectivity):
    rng = np.random.default_rng(connectivity + len(objective))
    checked = 0
    for trial in range(6):
        shape = tuple(int(v) for v in rng.integers(40, 120, size=2))
        costmap = rng.uniform(1.0, 10.0, size=shape)
        costmap[rng.random(shape) < 0.1 * (trial % 3)] = np.nan  # none, 10 %, 20 % blocked
        start = tuple(int(v) for v in rng.integers(0, shape))
        goal = tuple(int(v) for v in rng.integers(0, shape))
        costmap[start] = costmap[goal] = 2.0
        grid = prepare(costmap)
        one = grid_search(grid, start, goal, get_objective(objective), connectivity, trial % 2 == 0, threads=False)
        two = grid_search(grid, start, goal, get_objective(objective), connectivity, trial % 2 == 0, threads=True)
        assert two.found == one.found
        if not one.found:
            continue
        assert two.cost == pytest.approx(one.cost, rel=1e-9)
        if trial % 2 == 0:  # corner cutting allowed: scikit-image's rule
            assert two.cost == pytest.approx(reference_cost(costmap, start, goal, objective, connectivity), rel=1e-9)
        assert path_cost(costmap, two.cells, objective) == pytest.approx(two.cost, rel=1e-9)
        assert tuple(two.cells[0]) == start and tuple(two.cells[-1]) == goal
        assert np.abs(np.diff(two.cells, axis=0)).max(initial=0) <= 1
        checked += 1
    assert checked >= 4


def test_repeated_two_thread_plans_are_all_exact():
    # the sides race differently on every run (which labels the other sees, which side stops
    # first): every run must give the one-thread optimum
    for seed, maker in ((1, random_costmap), (2, smooth_costmap)):
        costmap = maker(128, seed=seed)
        grid = prepare(costmap)
        start, goal = ((0, 0), (127, 127)) if maker is random_costmap else ((5, 5), (122, 122))
        one = grid_search(grid, start, goal, get_objective("cost_distance"), 8, True, threads=False)
        costs = [grid_search(grid, start, goal, get_objective("cost_distance"), 8, True, threads=True).cost
                 for _ in range(8)]
        assert costs == pytest.approx([one.cost] * len(costs), rel=1e-9)


def test_an_oriented_cost_distance_plan_on_two_threads_is_exact(monkeypatch):
    # the direction table (8 entries a cell) on two threads; oriented cell_sum keeps one thread
    # (its virtual start)
    used = []
    search_both = two_threads.search_both
    monkeypatch.setattr(two_threads, "search_both", lambda *args: used.append(1) or search_both(*args))
    rng = np.random.default_rng(6)
    costmap = rng.uniform(1.0, 10.0, size=(8, 90, 110))
    costmap[rng.random(costmap.shape) < 0.05] = np.nan
    costmap[:, 0, 0] = costmap[:, 89, 109] = 2.0
    grid = prepare(costmap)
    one = grid_search(grid, (0, 0), (89, 109), get_objective("cost_distance"), 8, True, threads=False)
    two = grid_search(grid, (0, 0), (89, 109), get_objective("cost_distance"), 8, True, threads=True)
    assert used == [1] and two.found and two.cost == pytest.approx(one.cost, rel=1e-9)
    assert planner.path_cost(costmap, two.cells, "cost_distance") == pytest.approx(two.cost, rel=1e-9)


def test_no_path_and_a_time_limit_on_two_threads(monkeypatch):
    costmap = random_costmap(80, seed=3)
    costmap[:, 40] = np.nan  # a wall: the sides run dry apart
    walled = grid_search(prepare(costmap), (0, 0), (79, 79), get_objective("cell_sum"), 8, True, threads=True)
    assert not walled.found and walled.message.startswith("no path")
    # the clock is read every BUDGET_CHUNK expansions of each side: a few here
    monkeypatch.setattr(grid_search_module, "BUDGET_CHUNK", 16)
    late = grid_search(prepare(random_costmap(80, seed=3)), (0, 0), (79, 79), get_objective("cell_sum"), 8, True,
                       time_limit=1e-9, threads=True)
    assert not late.found and late.message.startswith("time limit of 1e-09 s reached")


def test_each_sides_pool_grown_from_a_few_entries_keeps_the_optimum(monkeypatch):
    # each side stops (FULL) before an expansion its own pool might not hold, its thread grows the
    # pool and goes on
    grown = []  # per growth, the side: side 0 grows the state's heap keys with its pool, side 1 none
    slots_grown = two_threads.slots_grown
    monkeypatch.setattr(two_threads, "slots_grown",
                        lambda *args: grown.append(0 if args[1].size else 1) or slots_grown(*args))
    grid = prepare(random_costmap(90, seed=4))
    problem = GridProblem(grid, get_objective("cost_distance"), 8, True)
    queue = problem.queue(True, True, 89)
    n = grid.cell_count
    state = SearchState(2 * n)
    state.hnode, state.hkey = np.empty(16, np.int32), np.empty(16)
    state.begin()
    cells, status, _, best = two_threads.search_both(problem, state, 0, n - 1, queue, 1 << 62, None)
    assert status == search_rules.FOUND and cells[0].tolist() == [0, 0] and cells[-1].tolist() == [89, 89]
    assert len(grown) >= 3  # 8 slots a side at first: grown to 64 or more on one side at least
    # which side expands how much is the threads' race (under load one side may do nearly all the
    # work): side 0's pool is the state's once grown, and its heap keys always as large
    assert (state.hnode.size > 16) == (0 in grown)
    assert state.hkey.size == state.hnode.size  # a heap search's halves next
    one = grid_search(grid, (0, 0), (89, 89), get_objective("cost_distance"), 8, True, threads=False)
    assert best[0] == pytest.approx(one.cost, rel=1e-12)


def test_heap_searches_after_grown_two_thread_searches_on_pooled_states():
    # plans of mixed sizes share the pooled states: a two-thread search that grew side 0's pool
    # once left the state's heap keys at their old size, and a heap search after it wrote past
    # them (heap corruption: aborts of the process a few thousand plans later)
    rng = np.random.default_rng(2)
    for _ in range(300):
        side = int(rng.integers(3, 40))
        costmap = rng.uniform(1.0, 10.0, (side, side))
        grid = prepare(costmap)
        two = grid_search(grid, (0, 0), (side - 1, side - 1), get_objective("cell_sum"), 8, True, threads=True)
        one = grid_search(grid, (0, 0), (side - 1, side - 1), get_objective("cell_sum"), 8, True, threads=False)
        assert two.cost == pytest.approx(one.cost, rel=1e-9)  # (the state's keep_heap refuses unequal arrays)


def test_two_threads_only_for_long_plans_alone_in_the_process_with_a_core_idle(monkeypatch):
    monkeypatch.setattr(two_threads, "cores", lambda: 2)
    monkeypatch.setattr(two_threads, "load", lambda: 1.2)  # this process and a little more
    assert two_threads.wanted(two_threads.MIN_REACH, 1)
    assert not two_threads.wanted(two_threads.MIN_REACH - 1, 1)
    assert not two_threads.wanted(two_threads.MIN_REACH, 2)  # another plan of this process running
    monkeypatch.setattr(two_threads, "cores", lambda: 1)
    assert not two_threads.wanted(two_threads.MIN_REACH, 1)
    monkeypatch.setattr(two_threads, "cores", lambda: 2)
    monkeypatch.setattr(two_threads, "load", lambda: 1.6)  # no core idle
    assert not two_threads.wanted(two_threads.MIN_REACH, 1)
    monkeypatch.setattr(two_threads, "load", lambda: 1.2)
    used = []
    search_both = two_threads.search_both
    monkeypatch.setattr(two_threads, "search_both", lambda *args: used.append(1) or search_both(*args))
    costmap = random_costmap(two_threads.MIN_REACH + 1, seed=5)
    corner = (two_threads.MIN_REACH, two_threads.MIN_REACH)
    first = planner.plan(costmap, (0, 0), corner)
    assert used == [1]
    with two_threads.counted() as running:  # as if another thread were planning
        assert running == 1
        second = planner.plan(costmap, (0, 0), corner)
    assert used == [1] and second.cost == pytest.approx(first.cost, rel=1e-9)
    assert planner.plan(costmap, (0, 0), (10, 10)).found and used == [1]  # short: one thread
