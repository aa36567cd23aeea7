"""planner.warm_up compiles every array type a plan may meet, so that no first request pays numba."""

import numpy as np

import planner.search as search
from planner import plan, warm_up


def test_a_read_only_costmap_plans_on_what_warm_up_compiled() -> None:
    warm_up()
    compiled = len(search.drive.signatures)
    for dtype in (np.float32, np.float64):
        for shape in ((5, 5), (8, 5, 5)):
            costmap = np.ones(shape, dtype=dtype)
            costmap.flags.writeable = False  # how the service's store hands costmaps over
            plan(costmap, (0, 0), (4, 4))
    assert len(search.drive.signatures) == compiled
