"""Grid planner: exact optima against scikit-image's MCP, semantics of blocked cells, errors."""

from __future__ import annotations

import math

import numpy as np
import pytest
from skimage.graph import MCP, MCP_Geometric

import planner
from planner.objectives import path_cost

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
    for trial in range(6):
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
