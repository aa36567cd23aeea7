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


def test_a_landmark_search_runs_on_what_warm_up_compiled() -> None:
    from planner import landmarks
    from planner.grid import prepare
    from planner.methods.grid_search import grid_search
    from planner.objectives import get_objective

    # the landmark kernel is compiled inside drive's signatures (its arguments' types are those of
    # every search): none added
    warm_up()
    compiled = len(search.drive.signatures)
    for dtype in (np.float32, np.float64):
        costmap = np.random.default_rng(0).uniform(1.0, 10.0, (6, 6)).astype(dtype)
        costmap.flags.writeable = False
        grid, objective = prepare(costmap), get_objective("cell_sum")
        path = grid_search(grid, (0, 0), (5, 5), objective, 8, True,
                           landmarks=landmarks.build(grid, objective, 8, True, count=2))
        assert path.found
    assert len(search.drive.signatures) == compiled > 0
