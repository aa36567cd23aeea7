"""Every scenario of the Moving AI benchmark maps in ../shared/data/movingai reproduced (the
``slow`` tier: about 30 s of CPU); the fast tier reproduces every 20th scenario of the 256² map,
which spans the lengths of its .scen file (they are sorted by length). A 512² map's every 20th is
not run: the slow tier runs each of its scenarios already, and the fast tier not at all (0.5-1.4 s
of CPU each).

Rules of the benchmark: 8-connected, unit cell costs, axial step 1, diagonal √2, no corner
cutting — i.e. ``objective="cost_distance"`` (a step costs its length × the mean of two unit
costs), ``corner_cutting=False``. Stored optima are rounded, so agreement is to 1e-4 relative.
"""

from __future__ import annotations

import os
import time
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path

import numpy as np
import pytest

import planner
from tests.testkit.data import shared_data

PASSABLE = frozenset(".GS")


def read_map(path: Path) -> np.ndarray:
    """A ``.map`` file as a costmap: 1.0 passable, NaN blocked (row 0 = first map row)."""
    lines = path.read_text().splitlines()
    height = int(lines[1].split()[1])
    width = int(lines[2].split()[1])
    rows = lines[4:4 + height]
    grid = np.array([[ch in PASSABLE for ch in row[:width]] for row in rows])
    assert grid.shape == (height, width)
    return np.where(grid, 1.0, np.nan)


def read_scenarios(path: Path) -> list[tuple[tuple[int, int], tuple[int, int], float]]:
    """(start, goal, optimal length) per scenario; x is the column, y the row."""
    out = []
    for line in path.read_text().splitlines()[1:]:
        fields = line.split("\t")
        if len(fields) < 9:
            continue
        sx, sy, gx, gy = (int(v) for v in fields[4:8])
        out.append(((sy, sx), (gy, gx), float(fields[8])))
    return out


MAPS = ["Berlin_0_256.map", "Paris_0_512.map", "random512-10-0.map", "random512-25-0.map"]
FAST_MAP = "Berlin_0_256.map"  # the fast tier's map (its every 20th)


@pytest.mark.parametrize("name, stride", [
    *(pytest.param(name, 1, id=f"{name}-every", marks=[pytest.mark.slow]) for name in MAPS),
    pytest.param(FAST_MAP, 20, id=f"{FAST_MAP}-every-20th")])
def test_every_scenario_is_reproduced(name, stride):
    folder = shared_data("movingai")
    if not (folder / name).exists():
        pytest.skip(f"{folder / name} is absent")
    costmap = read_map(folder / name)
    scenarios = read_scenarios(folder / f"{name}.scen")
    assert len(scenarios) > 100
    scenarios = scenarios[stride - 1::stride]

    def solve(scenario):
        start, goal, optimum = scenario
        path = planner.plan(costmap, start, goal, objective="cost_distance", connectivity=8,
                            corner_cutting=False, method="astar")
        if not path.found or abs(path.cost - optimum) > 1e-4 * max(optimum, 1.0):
            return start, goal, optimum, path.cost, path.message
        return None

    # The compiled search releases the GIL: threads share the cores (and check thread safety).
    began = time.perf_counter()
    with ThreadPoolExecutor(max_workers=min(4, os.cpu_count() or 1)) as pool:
        wrong = [result for result in pool.map(solve, scenarios) if result is not None]
    seconds = time.perf_counter() - began
    print(f"{name}: {len(scenarios)} scenarios in {seconds:.2f} s")
    assert not wrong, f"{len(wrong)} of {len(scenarios)} scenarios differ, e.g. {wrong[:3]}"


def test_landmark_searches_reproduce_every_20th_scenario():
    """The landmark (ALT) search of a kept grid (planner/landmarks.py), its table built for the
    benchmark's rules though ``pays`` declines unit costs, on the fast tier's scenarios."""
    from planner import landmarks
    from planner.grid import prepare
    from planner.methods.grid_search import grid_search
    from planner.objectives import get_objective

    folder = shared_data("movingai")
    if not (folder / FAST_MAP).exists():
        pytest.skip(f"{folder / FAST_MAP} is absent")
    grid = prepare(read_map(folder / FAST_MAP))
    objective = get_objective("cost_distance")
    table = landmarks.build(grid, objective, 8, False)
    assert table is not None and table.count == landmarks.MAX_LANDMARKS
    wrong = []
    for start, goal, optimum in read_scenarios(folder / f"{FAST_MAP}.scen")[19::20]:
        path = grid_search(grid, start, goal, objective, 8, False, landmarks=table)
        if not path.found or abs(path.cost - optimum) > 1e-4 * max(optimum, 1.0):
            wrong.append((start, goal, optimum, path.cost))
    assert not wrong, wrong[:3]
