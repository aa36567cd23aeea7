"""The search kernel's plain variants (planner.search._compiled): where drive takes one, it runs
the general kernel's search step for step — the same expansions, path and cost."""

from __future__ import annotations

import numpy as np
import pytest

from planner import search, search_rules
from planner.grid import prepare
from planner.methods.grid_search import grid_search
from planner.objectives import get_objective


@pytest.mark.parametrize("objective", ["cell_sum", "cost_distance"])
@pytest.mark.parametrize("buckets", [True, False])
def test_a_plain_variant_searches_as_the_general_kernel(objective, buckets):
    rng = np.random.default_rng(len(objective) + buckets)
    costmap = rng.uniform(1.0, 10.0, size=(120, 90))
    costmap[rng.random(costmap.shape) < 0.12] = np.inf
    costmap[rng.random(costmap.shape) < 0.05] = np.nan  # unknown: blocked, in both
    costmap[0, 0] = costmap[-1, -1] = 2.0
    spec = get_objective(objective)
    kind = spec.heuristic_kind(8)
    plain, general = prepare(costmap), prepare(costmap, lethal=1e12)  # a lethal no entry reaches
    for grid, expected in ((plain, True), (general, False)):
        assert search.plain(1, 8, True, spec.geometric, grid.unknown_cost, grid.lethal, search_rules.BOTH, False,
                            kind, 0.5, 0.5) == expected
    def planned(grid):
        return grid_search(grid, (0, 0), (119, 89), spec, 8, True, "astar", buckets=buckets, threads=False)

    planned(general)  # a fresh state's first search may expand a few cells more (its bucket pool's order)
    one, other = planned(plain), planned(general)
    assert one.found and one.cost == other.cost and one.expanded == other.expanded
    assert np.array_equal(one.cells, other.cells)
