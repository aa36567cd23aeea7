"""The Moving AI benchmark maps in ../shared/data/movingai reproduced, each scenario's stored
optimum to 1e-4. Their .scen files list scenarios in buckets of ten by optimal length (bucket k:
lengths [4k, 4k + 4)), so every 10th scenario is one per bucket and spans every length the map
has. The ``slow`` tier runs the 256² map's every scenario and the 512² maps' every 10th (one per
bucket: 181, 167 and 184 scenarios; every one of them was 27 CPU-s of the suite's 707 in round
13's decisive run, about 3 now); the fast tier runs the 256² map's every 20th. The full set of
every map is a bench of the planner, not a test of each change: ``TERREX_MOVINGAI_ALL=1 pytest
tests/planner/test_planner_movingai.py`` (about 30 s of CPU).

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
FAST_MAP = "Berlin_0_256.map"  # the fast tier's map (its every 20th); the slow tier runs its every scenario
SAMPLE_STRIDE = 1 if os.environ.get("TERREX_MOVINGAI_ALL") == "1" else 10  # the 512² maps' scenarios: one per bucket


@pytest.mark.parametrize("name, stride", [
    pytest.param(FAST_MAP, 1, id=f"{FAST_MAP}-every", marks=[pytest.mark.slow]),
    *(pytest.param(name, SAMPLE_STRIDE, id=f"{name}-every-{SAMPLE_STRIDE}", marks=[pytest.mark.slow])
      for name in MAPS if name != FAST_MAP),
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
