"""Costmaps and plans beyond one trained model on its own grid, in a real ``terrex serve``:
builtin:geometric, heading bins (min, a bin, all), maps at another resolution than the model's
(resampled, and back), the ROS formats, oriented and risk-aware plans, nav_msgs/Path out."""

from __future__ import annotations

import json

import numpy as np
import pytest
from tests.testkit.service import assert_problem
from tests.testkit.service import map_json, npy

from costmodel import read_map
from costmodel.model.geometric import GeometricModel
from costmodel.ros.gridmap import gridmap_from_json
from costmodel.core.resample import resample
from costmodel.model.costmaps import score

GEOMETRIC = "builtin:geometric"


@pytest.fixture(scope="module")
def server(shared_server):
    """The session's shared service (tests/conftest.py): these tests store maps and costmaps of
    their own and read nothing else back."""
    return shared_server


@pytest.fixture(scope="module")
def spot_map(sim_run_files):
    """A simulated terrain cut to 120 x 140 cells (keeps 16 heading bins quick)."""
    terrain = read_map(sim_run_files["spot"][0])
    return terrain.layer("elevation")[:120, :140].copy()


def post_map(client, elevation, resolution=0.075) -> str:
    response = client.post("/v1/maps", json=map_json(elevation, resolution))
    assert response.status_code in (200, 201), response.text
    return response.json()["id"]


def test_builtin_geometric_with_heading_bins(client, spot_map):
    from costmodel import TerrainMap

    terrain = TerrainMap({"elevation": spot_map}, 0.075)
    model = GeometricModel("spot")
    map_id = post_map(client, spot_map)
    response = client.post("/v1/costmaps", json={"map_id": map_id, "model": GEOMETRIC, "robot": "spot"})
    assert response.status_code == 201, response.text
    info = response.json()
    assert info["model"] == GEOMETRIC and info["robot"] == "spot" and info["headings"] == 16
    assert info["layers"] == ["mean"] and info["shape"] == list(spot_map.shape) and info["resampled_from"] is None
    link = info["links"]["self"]
    np.testing.assert_array_equal(npy(client.get(f"{link}?format=npy")), model.costmap(terrain))
    all_bins = npy(client.get(f"{link}?format=npy&heading=all"))
    np.testing.assert_array_equal(all_bins, model.costmap(terrain, heading="all"))
    np.testing.assert_array_equal(npy(client.get(f"{link}?format=npy&heading=5")), all_bins[5])
    rows = client.get(f"{link}?format=json&heading=5").json()["data"]
    finite = np.isfinite(all_bins[5])
    r, c = np.argwhere(finite)[0]
    assert rows[r][c] == pytest.approx(float(all_bins[5][r, c]), rel=1e-6)
    assert client.get(f"{link}?format=png&heading=5").content[:4] == b"\x89PNG"
    # the same request again is the cache; a heading in the body selects the links
    again = client.post("/v1/costmaps", json={"map_id": map_id, "model": GEOMETRIC, "robot": "spot", "heading": 3})
    assert again.status_code == 200 and again.json()["links"]["npy"].endswith("heading=3")
    # bad headings and combinations: 4xx problems naming the field
    assert "heading 16" in assert_problem(client.get(f"{link}?format=npy&heading=16"), 422)["detail"]
    assert "only format=npy" in assert_problem(client.get(f"{link}?format=json&heading=all"), 422)["detail"]
    assert_problem(client.get(f"{link}?heading=north"), 422, "validation")
    assert "no sigma layer" in assert_problem(client.get(f"{link}?format=npy&layer=sigma"), 422)["detail"]
    # builtin:geometric needs a robot; unknown built-ins and robots are refused
    needs = assert_problem(client.post("/v1/costmaps", json={"map_id": map_id, "model": GEOMETRIC}), 422)
    assert "give robot" in needs["detail"]
    assert_problem(client.post("/v1/costmaps", json={"map_id": map_id, "model": "builtin:magic", "robot": "spot"}),
                   422, "validation")
    assert_problem(client.post("/v1/costmaps", json={"map_id": map_id, "model": GEOMETRIC, "robot": "nobody"}), 404)
    # the prefix is reserved: no stored model can be named with a ':'
    assert client.post("/v1/models/builtin:geometric/versions", files={"weights": ("w", b"x")}).status_code == 422
    # a heading-free robot's geometric costmap has one bin
    scarab = client.post("/v1/costmaps", json={"map_id": map_id, "model": GEOMETRIC, "robot": "scarab2"}).json()
    assert scarab["headings"] == 1
    assert npy(client.get(f"{scarab['links']['self']}?format=npy&heading=all")).shape == (1, *spot_map.shape)


def test_a_map_at_another_resolution_is_resampled(client, spot_map):
    from costmodel import TerrainMap

    fine = resample(TerrainMap({"elevation": spot_map}, 0.075), 0.05)
    map_id = post_map(client, fine.layer("elevation"), 0.05)
    model = GeometricModel("scarab2")
    body = {"map_id": map_id, "model": GEOMETRIC, "robot": "scarab2"}
    on_model = client.post("/v1/costmaps", json=body).json()
    scored = score(model, fine)
    expected, grid = scored.mean, scored.terrain
    assert on_model["resolution"] == pytest.approx(0.075) and on_model["resampled_from"] == pytest.approx(0.05)
    assert on_model["shape"] == list(grid.shape) and not on_model["on_map_grid"]
    np.testing.assert_array_equal(npy(client.get(on_model["links"]["npy"])), expected)
    back = client.post("/v1/costmaps", json={**body, "resample_back": True}).json()
    assert back["id"] != on_model["id"] and back["on_map_grid"] and back["shape"] == list(fine.shape)
    assert back["resolution"] == pytest.approx(0.05)
    np.testing.assert_allclose(npy(client.get(back["links"]["npy"])),
                               score(model, fine, resample_back=True).mean, rtol=1e-6, equal_nan=True)
    # the grid_map of a resampled costmap carries the resampled map's layers beside the cost
    message = client.get(on_model["links"]["grid_map"]).json()
    read = gridmap_from_json(message)
    assert read.resolution == pytest.approx(0.075) and read.shape == grid.shape
    np.testing.assert_allclose(read.layer("cost"), expected, rtol=1e-6, equal_nan=True)
    np.testing.assert_allclose(read.layer("elevation"), grid.layer("elevation"), rtol=1e-6, equal_nan=True)


def test_ros_formats(client, spot_map):
    from costmodel import TerrainMap
    from costmodel.ros import outputs as ros_outputs

    terrain = TerrainMap({"elevation": spot_map}, 0.075)
    map_id = post_map(client, spot_map)
    info = client.post("/v1/costmaps", json={"map_id": map_id, "model": GEOMETRIC, "robot": "scarab2"}).json()
    link = info["links"]["self"]
    costs = GeometricModel("scarab2").costmap(terrain)
    for fmt, ros in (("grid_map", 2), ("grid_map_ros1", 1)):
        message = client.get(f"{link}?format={fmt}").json()
        assert ("header" in message) == (ros == 2) and ("header" in message["info"]) == (ros == 1)
        assert message["layers"] == ["elevation", "cost"]
        np.testing.assert_array_equal(gridmap_from_json(message).layer("cost"), costs)
    nav2 = client.get(f"{link}?format=nav2_costmap&lethal=6").json()
    assert nav2["metadata"]["size_x"] == spot_map.shape[1]
    assert nav2["data"] == ros_outputs.nav2_costmap_values(costs, 1.0, 6.0).ravel().tolist()
    inflated = client.get(f"{link}?format=nav2_costmap&lethal=6&inflate=0.3").json()["data"]
    assert 253 in inflated and 253 not in nav2["data"]
    occupancy = client.get(f"{link}?format=occupancy_grid").json()
    assert occupancy["data"] == ros_outputs.occupancy_values(costs).ravel().tolist()
    bag = client.get(f"{link}?format=mcap")
    assert bag.status_code == 200 and bag.content[:5] == b"\x89MCAP"
    assert "filename" in bag.headers["content-disposition"]
    assert_problem(client.get(f"{link}?format=nav2_costmap&free=5&lethal=2"), 422)
    assert_problem(client.get(f"{link}?format=nav2_costmap&inflate=-1"), 422, "validation")
    assert_problem(client.get(f"{link}?format=geotiff"), 422, "validation")


def test_oriented_plans_and_paths(client, spot_map):
    import planner
    from costmodel import TerrainMap
    from planner.world import GridGeometry

    terrain = TerrainMap({"elevation": spot_map}, 0.075)
    map_id = post_map(client, spot_map)
    height, width = spot_map.shape
    start, goal = {"x": 0.2 * width * 0.075, "y": 0.3 * height * 0.075}, {"x": 0.8 * width * 0.075, "y": 0.7 * height * 0.075}
    request = {"map_id": map_id, "model": GEOMETRIC, "robot": "spot", "start": start, "goal": goal, "unknown_cost": 10}
    response = client.post("/v1/plans", json=request)
    assert response.status_code == 200, response.text
    plan = response.json()
    assert plan["found"] and plan["headings"] == 16 and plan["model"] == GEOMETRIC and plan["risk"] == 0
    oriented = GeometricModel("spot").costmap(terrain, heading="all")
    world = planner.plan_world(oriented, GridGeometry(0.075), (start["x"], start["y"]), (goal["x"], goal["y"]),
                               unknown_cost=10)
    assert plan["cost"] == pytest.approx(world.cost, rel=1e-9) and plan["cells"] == world.path.cells.tolist()
    # the same path as nav_msgs/Path, ROS 2 and ROS 1 names, with headings
    path = client.post("/v1/plans?format=path", json=request).json()
    assert len(path["poses"]) == len(plan["cells"]) and path["header"]["frame_id"] == "map"
    quaternion = path["poses"][0]["pose"]["orientation"]
    assert quaternion["z"] == pytest.approx(np.sin(world.yaw[0] / 2)) and "nanosec" in path["header"]["stamp"]
    ros1 = client.post("/v1/plans?format=path_ros1", json=request).json()
    assert "nsecs" in ros1["header"]["stamp"] and len(ros1["poses"]) == len(path["poses"])
    # two robots' geometric paths on one map
    both = client.post("/v1/plans", json={**request, "robot": None, "robots": ["spot", "scarab2"]}).json()["plans"]
    assert [p["headings"] for p in both] == [16, 1] and both[0]["cost"] == pytest.approx(plan["cost"])
    # refused: risk without σ, a path format for several robots (OMPL on heading bins plans:
    # tests/app/service/test_service_ompl_oriented.py)
    risky = assert_problem(client.post("/v1/plans", json={**request, "risk": 1.0}), 422)
    assert "needs σ" in risky["detail"]
    assert_problem(client.post("/v1/plans", json={**request, "risk": -1}), 422, "validation")
    several = client.post("/v1/plans?format=path", json={**request, "robot": None, "robots": ["spot"]})
    assert "one nav_msgs/Path" in assert_problem(several, 422)["detail"]
    assert_problem(client.post("/v1/plans?format=gpx", json=request), 422, "validation")
    assert json.loads(client.post("/v1/plans", json={**request, "robot": "nobody"}).text)["status"] == 404
