"""OMPL plans on a heading-aware costmap in a real ``terrex serve``: planned on its 16 heading
bins (each motion in the bin of its direction), not refused."""

from __future__ import annotations

import numpy as np
import pytest
from tests.testkit.service import map_json

from costmodel import TerrainMap, read_map
from costmodel.model.geometric import GeometricModel


@pytest.fixture(scope="module")
def server(shared_server):
    """The session's shared service: this module stores a map and costmaps of its own."""
    return shared_server


def test_ompl_plans_on_the_heading_bins_of_a_costmap(client, sim_run_files):
    import planner
    from planner.grid import prepare
    from planner.traversal import oriented_polyline_cost

    elevation = read_map(sim_run_files["spot"][0]).layer("elevation")[:80, :90].copy()
    response = client.post("/v1/maps", json=map_json(elevation, 0.075))
    assert response.status_code in (200, 201), response.text
    start, goal = {"x": 10 * 0.075, "y": 8 * 0.075}, {"x": 80 * 0.075, "y": 70 * 0.075}
    request = {"map_id": response.json()["id"], "model": "builtin:geometric", "robot": "spot", "start": start,
               "goal": goal, "unknown_cost": 10, "method": "ompl:sorrtstar", "time_limit": 2.0, "seed": 5}
    answer = client.post("/v1/plans", json=request)
    assert answer.status_code == 200, answer.text
    plan = answer.json()
    assert plan["found"] and plan["headings"] == 16 and plan["stats"]["method"] == "ompl:sorrtstar"
    assert len(plan["costs"]) == len(plan["path"]["poses"]) == plan["stats"]["poses"]
    # its cost is the oriented metric of its own polyline, on the model's 16 bins
    oriented = GeometricModel("spot").costmap(TerrainMap({"elevation": elevation}, 0.075), heading="all")
    xy = np.array([[p["pose"]["position"]["x"], p["pose"]["position"]["y"]] for p in plan["path"]["poses"]])
    points = xy[:, ::-1] / 0.075 - 0.5  # (row, col) cell coordinates
    layers = prepare(oriented, unknown_cost=10).padded_layers()
    assert plan["cost"] == pytest.approx(oriented_polyline_cost(layers, points), rel=1e-9)
    grid = planner.plan(oriented, (8, 10), (70, 80), objective="cost_distance", corner_cutting=False,
                        unknown_cost=10)
    assert plan["cost"] <= 1.25 * grid.cost  # anytime: near the oriented grid optimum in 2 s
