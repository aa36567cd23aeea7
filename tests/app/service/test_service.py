"""The HTTP service as a user drives it: a real ``terrex serve`` process over HTTP.

Maps in (native JSON, grid_map JSON, HDF5), costmaps out (cached, in every format), paths
planned for one or several robots, the model registry, robot profiles.
"""

from __future__ import annotations

import base64
import io
import json
import pickle
import zipfile

import numpy as np
import pytest

from tests.testkit.service import Server, add_default_model, map_json, upload_model
from tests.testkit.service import assert_problem
from tests.testkit.readiness import wait_warm



@pytest.fixture(scope="module")
def server(tmp_path_factory, model_dirs):
    server = Server(tmp_path_factory.mktemp("svc") / "data").start()
    with server.client() as client:
        for robot, folder in model_dirs.items():
            add_default_model(client, robot, folder)
    yield server
    server.stop()



def test_serve_prints_its_url_and_a_request_to_paste(server):
    printed = server.log.read_text()
    assert f"Terrex serving on {server.base}" in printed
    assert f"curl -s -X POST {server.base}/v1/plans" in printed


def test_health_docs_and_metrics(server, client):
    assert client.get("/v2/health/live").json() == {"status": "live"}
    ready = client.get("/v2/health/ready")
    assert ready.status_code == 200 and ready.json()["ready"] is True
    # the warm-up thread ends (planner, default models, compute workers), every step done (not a
    # deadline passed): readiness says so (a failed step fails here at once, with the start's state)
    wait_warm(server)
    assert client.get("/v2/health/ready").json()["warm"] is True
    assert "swagger" in client.get("/docs").text.lower()
    paths = client.get("/openapi.json").json()["paths"]
    assert {"/v1/maps", "/v1/costmaps", "/v1/plans", "/v1/jobs", "/v1/models/{name}/versions"} <= set(paths)
    # described in app.service.app.ROUTERS' order, though the plans router is included (matched) first
    order = list(paths)
    assert order[0] == "/v2/health/live" and order.index("/v1/costmaps") < order.index("/v1/plans") < order.index("/v1/jobs")
    metrics = client.get("/metrics")
    assert metrics.headers["content-type"].startswith("text/plain")
    assert 'terrex_http_requests_total{method="GET",route="/v2/health/live",status="200"}' in metrics.text
    assert 'terrex_jobs{state="queued"}' in metrics.text
    assert client.get("/v1/session").json() == {"token_required": False, "authenticated": True}  # no token set
    assert client.post("/v1/session", json={"token": "anything"}).status_code == 204


def test_robot_profiles(client):
    names = [robot["name"] for robot in client.get("/v1/robots").json()["robots"]]
    assert {"scarab2", "spot", "pioneer3at"} <= set(names)
    scarab = client.get("/v1/robots/scarab2").json()
    assert scarab["window"] == 8 and scarab["channels"] == ["elevation", "a", "b"]
    assert scarab["default_model"] == "scarab2@default" and scarab["default_model_resolved"] == "scarab2@1"
    profile = {"kind": "wheeled", "window": 14, "channels": ["elevation"], "cost_methods": ["slope"],
               "default_cost": "slope", "footprint": [0.99, 0.67], "mass": 50.0}
    created = client.put("/v1/robots/husky", json=profile)
    assert created.status_code == 201 and created.json()["default_model_resolved"] is None
    replaced = client.put("/v1/robots/husky", json={**profile, "window": 16})
    assert replaced.status_code == 200 and replaced.json()["window"] == 16
    # a window that does not cover the footprint (0.75 m < 0.99 m) is refused, naming both
    small = assert_problem(client.put("/v1/robots/husky", json={**profile, "window": 10}), 422)
    assert "window" in small["detail"] and "footprint" in small["detail"]
    assert_problem(client.put("/v1/robots/husky", json={**profile, "resolution": 1e-300}), 422, "validation")
    assert_problem(client.put("/v1/robots/husky", json={**profile, "default_cost": "angle"}), 422, "validation")
    assert_problem(client.get("/v1/robots/nobody"), 404, "not-found")


def test_model_versions_are_immutable_and_uploads_are_data(client, model_dirs):
    folder = model_dirs["scarab2"]
    second = upload_model(client, "scarab2-test", folder)
    assert second.status_code == 201 and second.headers["location"] == "/v1/models/scarab2-test/versions/1"
    again = upload_model(client, "scarab2-test", folder).json()
    assert again["version"] == 2 and again["card"]["name"] == "scarab2-test" and again["card"]["version"] == 2
    weights = client.get("/v1/models/scarab2-test/versions/1/weights")
    assert weights.content == (folder / "model.safetensors").read_bytes()
    assert client.get("/v1/models/scarab2-test/versions/latest").json()["version"] == 2
    assert client.delete("/v1/models/scarab2-test/versions/2").status_code == 204
    assert_problem(client.get("/v1/models/scarab2-test/versions/2"), 404, "not-found")
    assert upload_model(client, "scarab2-test", folder).json()["version"] == 3  # numbers are never reused
    assert client.put("/v1/models/scarab2-test/aliases/stable", json={"version": 3}).json()["ref"] == "scarab2-test@3"
    assert client.get("/v1/models/scarab2-test").json()["aliases"] == {"stable": 3}
    assert_problem(client.put("/v1/models/scarab2-test/aliases/stable", json={"version": 2}), 404, "not-found")
    assert_problem(client.put("/v1/models/scarab2-test/aliases/latest", json={"version": 3}), 422, "invalid-input")

    card = (folder / "card.json").read_bytes()
    zipped = io.BytesIO()
    with zipfile.ZipFile(zipped, "w") as archive:
        archive.writestr("data.pkl", pickle.dumps({"w": [1.0]}))
    for payload, kind in ((pickle.dumps({"weights": [1.0, 2.0]}), "pickle"), (zipped.getvalue(), "zip")):
        refused = client.post("/v1/models/evil/versions", files={"weights": ("model.safetensors", payload), "card": ("card.json", card)})
        assert kind in assert_problem(refused, 422, "invalid-input")["detail"]
    tampered = bytearray((folder / "model.safetensors").read_bytes())
    tampered[-1] ^= 0xFF
    refused = client.post("/v1/models/evil/versions", files={"weights": ("w", bytes(tampered)), "card": ("c", card)})
    assert "sha256" in assert_problem(refused, 422, "invalid-input")["detail"]
    assert_problem(client.post("/v1/models/evil/versions", files={"weights": ("w", b"x")}), 422, "invalid-input")
    assert_problem(client.get("/v1/models/evil"), 404, "not-found")
    assert_problem(client.post("/v1/models/evil/versions", json={}), 415, "unsupported-media-type")


def test_maps_in_every_encoding(client, sim_run_files):
    from costmodel import read_map

    path = sim_run_files["scarab2"][0]
    terrain = read_map(path)
    uploaded = client.post("/v1/maps", files={"file": (path.name, path.read_bytes())})
    assert uploaded.status_code == 201, uploaded.text
    info = uploaded.json()
    assert info["shape"] == list(terrain.shape) and info["channels"] == ["elevation", "a", "b"]
    assert uploaded.headers["location"] == f"/v1/maps/{info['id']}"
    raw = client.post("/v1/maps", content=path.read_bytes(), headers={"content-type": "application/x-hdf5"})
    assert raw.status_code == 200 and raw.json()["id"] == info["id"]  # same content, same id
    layers = {name: {"dtype": "float32", "shape": list(terrain.shape),
                     "base64": base64.b64encode(terrain.layer(name).astype("<f4").tobytes()).decode()}
              for name in terrain.channels}
    as_json = {"resolution": terrain.resolution, "origin": [terrain.origin_x, terrain.origin_y],
               "frame": terrain.frame, "layers": layers}
    assert client.post("/v1/maps", json=as_json).json()["id"] == info["id"]
    nested = client.post("/v1/maps", json=map_json(np.array([[0.0, 0.1], [np.nan, 0.2]])))
    assert nested.status_code == 201 and nested.json()["layers"]["elevation"]["unknown_fraction"] == 0.25
    stored = client.get(f"/v1/maps/{info['id']}/file")
    assert stored.headers["content-type"] == "application/x-hdf5" and stored.content[:4] == b"\x89HDF"
    assert info["id"] in [m["id"] for m in client.get("/v1/maps").json()["maps"]]

    assert_problem(client.post("/v1/maps", json={"resolution": -1, "layers": {"elevation": [[1]]}}), 422)
    assert_problem(client.post("/v1/maps", json={"resolution": 1, "layers": {"elevation": [[1, 2], [3]]}}), 422)
    assert_problem(client.post("/v1/maps", json={"resolution": 1, "layers": {"elevation": [[None]]}}), 422)
    bad_b64 = {"resolution": 1, "layers": {"elevation": {"shape": [2, 2], "base64": "AAAA"}}}
    assert "bytes" in assert_problem(client.post("/v1/maps", json=bad_b64), 422)["detail"]
    assert "HDF5" in assert_problem(client.post("/v1/maps", content=b"\x80\x04junk",
                                                headers={"content-type": "application/x-hdf5"}), 422)["detail"]
    assert_problem(client.post("/v1/maps", content=b"{", headers={"content-type": "application/json"}), 422)
    assert_problem(client.post("/v1/maps", content=b"a", headers={"content-type": "text/plain"}), 415)


def test_grid_map_json(client):
    from costmodel.ros.gridmap import gridmap_from_json

    # A 4 x 3 cell grid_map; the importer owns the conventions, this checks the hand-over.
    message = {"header": {"frame_id": "odom"}, "info": {"resolution": 0.1, "length_x": 0.4, "length_y": 0.3,
               "pose": {"position": {"x": 0.0, "y": 0.0, "z": 0.0},
                        "orientation": {"x": 0.0, "y": 0.0, "z": 0.0, "w": 1.0}}},
               "layers": ["elevation"], "basic_layers": ["elevation"],
               "data": [{"layout": {"dim": [{"label": "column_index", "size": 3, "stride": 12},
                                            {"label": "row_index", "size": 4, "stride": 4}], "data_offset": 0},
                         "data": [float(i) for i in range(12)]}],
               "outer_start_index": 0, "inner_start_index": 0}
    expected = gridmap_from_json(message)
    response = client.post("/v1/maps", json=message)
    assert response.status_code == 201, response.text
    info = response.json()
    assert info["source"] == "grid_map" and info["shape"] == list(expected.shape) and info["frame"] == expected.frame
    enveloped = client.post("/v1/maps", json={"op": "publish", "topic": "/elevation_map", "msg": message})
    assert enveloped.status_code == 200, enveloped.text  # the same content: the map already stored
    assert enveloped.json()["id"] == info["id"]
    broken = {**message, "data": [{"layout": {"dim": []}, "data": [1.0]}]}
    assert_problem(client.post("/v1/maps", json=broken), 422)


def test_point_cloud_upload_goes_through_the_importer(client, tmp_path):
    importers = pytest.importorskip("costmodel.io.importers", reason="map importers not landed")
    points = np.random.default_rng(1).uniform([0, 0, 0], [2, 1, 0.3], size=(5000, 3))
    path = tmp_path / "cloud.npy"
    np.save(path, points)
    expected = importers.import_map(path, resolution=0.1)
    response = client.post("/v1/maps", files={"file": ("cloud.npy", path.read_bytes())}, data={"resolution": "0.1"})
    assert response.status_code == 201, response.text
    assert response.json()["shape"] == list(expected.shape) and response.json()["source"] == "npy"
    assert_problem(client.post("/v1/maps", files={"file": ("cloud.npy", path.read_bytes())},
                               data={"resolution": "-1"}), 422, "invalid-input")
    assert_problem(client.post("/v1/maps", files={"file": ("cloud.npy", b"\x93NUMPY garbage")},
                               data={"resolution": "0.1"}), 422, "invalid-input")


def test_costmap_formats_match_the_model(client, sim_run_files, model_dirs):
    from costmodel import load_model, read_map

    path = sim_run_files["scarab2"][0]
    map_id = client.post("/v1/maps", files={"file": (path.name, path.read_bytes())}).json()["id"]
    first = client.post("/v1/costmaps", json={"map_id": map_id, "robot": "scarab2"})
    assert first.status_code == 201, first.text
    costmap = first.json()
    assert costmap["model"] == "scarab2@1" and costmap["cached"] is False
    again = client.post("/v1/costmaps", json={"map_id": map_id, "model": "scarab2@default"})
    assert again.status_code == 200 and again.json()["id"] == costmap["id"] and again.json()["cached"] is True

    expected = load_model(model_dirs["scarab2"]).costmap(read_map(path))
    values = np.load(io.BytesIO(client.get(f"/v1/costmaps/{costmap['id']}?format=npy").content), allow_pickle=False)
    np.testing.assert_array_equal(values, expected)
    rows = client.get(f"/v1/costmaps/{costmap['id']}?format=json").json()["data"]
    assert np.array_equal(np.array(rows, dtype=float), expected.astype(float), equal_nan=True)
    png = client.get(f"/v1/costmaps/{costmap['id']}?format=png")
    assert png.headers["content-type"] == "image/png" and png.content[:8] == b"\x89PNG\r\n\x1a\n"
    grid = client.get(f"/v1/costmaps/{costmap['id']}?format=occupancy_grid").json()
    data = np.array(grid["data"]).reshape(grid["info"]["height"], grid["info"]["width"])
    assert grid["info"]["resolution"] == costmap["resolution"] and grid["header"]["frame_id"] == costmap["frame"]
    assert (data[np.isnan(expected)] == -1).all()
    known = ~np.isnan(expected)
    assert data[known].min() >= 0 and data[known].max() <= 100
    np.testing.assert_array_equal(data[known], np.clip(np.rint(100 * (expected[known] - 1) / 9), 0, 100))
    assert_problem(client.get(f"/v1/costmaps/{costmap['id']}?format=occupancy_grid&free=5&lethal=2"), 422)
    assert_problem(client.get(f"/v1/costmaps/{costmap['id']}?format=tiff"), 422, "validation")

    spot_map = client.post("/v1/costmaps", json={"map_id": map_id, "robot": "spot"}).json()
    assert spot_map["model"] == "spot@1" and spot_map["id"] != costmap["id"]
    assert_problem(client.post("/v1/costmaps", json={"map_id": "0" * 64, "robot": "spot"}), 404, "not-found")
    assert_problem(client.post("/v1/costmaps", json={"map_id": map_id, "model": "nobody@1"}), 404, "not-found")
    assert_problem(client.post("/v1/costmaps", json={"map_id": map_id, "robot": "husky2"}), 404, "not-found")
    elevation_only = map_json(np.zeros((20, 20)))
    mismatch = client.post("/v1/costmaps", json={"map": elevation_only, "robot": "scarab2"})
    assert "a" in assert_problem(mismatch, 422, "invalid-input")["detail"]  # the model needs layers a, b


def test_concurrent_requests_for_one_costmap_compute_it_once(server, sim_run_files):
    from concurrent.futures import ThreadPoolExecutor

    path = sim_run_files["spot"][1]
    with server.client() as client:
        map_id = client.post("/v1/maps", content=path.read_bytes(), headers={"content-type": "application/x-hdf5"}).json()["id"]

    def post(_):
        with server.client() as client:
            return client.post("/v1/costmaps", json={"map_id": map_id, "robot": "spot"})

    with ThreadPoolExecutor(4) as pool:
        answers = list(pool.map(post, range(4)))
    assert sorted(a.status_code for a in answers) == [200, 200, 200, 201]
    assert len({a.json()["id"] for a in answers}) == 1 and sum(not a.json()["cached"] for a in answers) == 1


def test_plans_for_one_and_several_robots(client, sim_run_files):
    from costmodel import read_map

    path = sim_run_files["scarab2"][0]
    terrain = read_map(path)
    map_id = client.post("/v1/maps", files={"file": (path.name, path.read_bytes())}).json()["id"]
    width, height = terrain.size_m
    start = {"x": terrain.origin_x + 0.3 * width, "y": terrain.origin_y + 0.3 * height}
    goal = {"x": terrain.origin_x + 0.7 * width, "y": terrain.origin_y + 0.6 * height}
    request = {"map_id": map_id, "robot": "scarab2", "start": start, "goal": goal}
    response = client.post("/v1/plans", json=request)
    assert response.status_code == 200, response.text
    plan = response.json()
    assert plan["found"] and plan["model"] == "scarab2@1" and plan["robot"] == "scarab2"
    poses = plan["path"]["poses"]
    assert plan["path"]["header"]["frame_id"] == terrain.frame and len(poses) == len(plan["cells"]) == len(plan["costs"])
    first = poses[0]["pose"]["position"]
    assert abs(first["x"] - start["x"]) <= terrain.resolution and abs(first["y"] - start["y"]) <= terrain.resolution
    costs = np.load(io.BytesIO(client.get(f"/v1/costmaps/{plan['costmap_id']}?format=npy").content))
    cells = np.array(plan["cells"])
    np.testing.assert_allclose(plan["costs"], costs[cells[:, 0], cells[:, 1]], rtol=1e-6)
    assert plan["cost"] == pytest.approx(float(costs[cells[:, 0], cells[:, 1]].astype(float).sum()), rel=1e-6)
    assert plan["stats"]["method"] == "astar" and plan["stats"]["expanded"] > 0 and plan["stats"]["length_m"] > 0

    dijkstra = client.post("/v1/plans", json={"costmap_id": plan["costmap_id"], "start": start, "goal": goal,
                                              "method": "dijkstra"}).json()
    assert dijkstra["cost"] == pytest.approx(plan["cost"], rel=1e-9)
    # RRT-Connect stops at its first solution: the limit is a hang guard (0.5 s of wall time
    # ran out at load 14 before a solution)
    continuous = client.post("/v1/plans", json={"costmap_id": plan["costmap_id"], "start": start, "goal": goal,
                                                "method": "ompl:rrtconnect", "time_limit": 20.0, "seed": 3})
    assert continuous.status_code == 200, continuous.text
    continuous = continuous.json()
    assert continuous["found"] and continuous["stats"]["objective"] == "cost_distance"  # no objective given
    unknown = client.post("/v1/plans", json={"costmap_id": plan["costmap_id"], "start": start, "goal": goal,
                                             "objective": "manhattan"})
    assert unknown.status_code == 422 and "cell_sum" in unknown.text          # the planner's objective names
    several = client.post("/v1/plans", json={**request, "robot": None, "robots": ["scarab2", "spot"]})
    assert several.status_code == 200, several.text
    plans = several.json()["plans"]
    assert [p["robot"] for p in plans] == ["scarab2", "spot"] and [p["model"] for p in plans] == ["scarab2@1", "spot@1"]
    assert plans[0]["cost"] == pytest.approx(plan["cost"])

    off_map = client.post("/v1/plans", json={**request, "goal": {"x": 1e4, "y": 0}})
    assert "off the map" in assert_problem(off_map, 422, "invalid-input")["detail"]
    assert_problem(client.post("/v1/plans", json={**request, "method": "teleport"}), 422)
    # a model with its robot must be that robot's
    wrong = assert_problem(client.post("/v1/plans", json={**request, "model": "spot@1"}), 422, "invalid-input")
    assert "is for robot 'spot', not 'scarab2'" in wrong["detail"]
    assert_problem(client.post("/v1/plans", json={**request, "robots": ["spot"]}), 422, "validation")
    assert_problem(client.post("/v1/plans", json={"robot": "spot", "start": start, "goal": goal}), 422, "validation")


def test_unknown_routes_and_methods_are_problems(client):
    assert_problem(client.get("/v1/nothing"), 404, None)
    assert_problem(client.delete("/v2/health/live"), 405, None)
    assert_problem(client.get("/v1/maps/not-a-sha"), 422, "validation")
    body = assert_problem(client.post("/v1/jobs", content=b"[1, 2", headers={"content-type": "application/json"}), 422)
    assert body["errors"]
    assert json.loads(client.get("/v1/jobs").text)["jobs"] == []
