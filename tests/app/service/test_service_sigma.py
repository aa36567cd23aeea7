"""An ensemble model in the service: σ as a second costmap layer in JSON, npy and PNG; the
OccupancyGrid stays the mean cost."""

from __future__ import annotations

import io

import numpy as np
import pytest
from tests.testkit.service import map_json, upload_model
from tests.testkit.synthetic import synthetic_run

from costmodel.learn.ensembles import train_ensemble
from costmodel.model.members import member_models


@pytest.fixture(scope="module")
def served(tmp_path_factory, shared_server):
    runs = [synthetic_run(seed, size=40, poses=200) for seed in range(4)]
    ensemble = train_ensemble(runs[:3], members=2, workers=1, robot="scarab2", cost="velocity", epochs=2,
                              architecture_id="terrex-cnn-v1")   # single-bin σ (heading-aware: test_ensemble_heading.py)
    folder = ensemble.save(tmp_path_factory.mktemp("ensemble") / "model")
    # the session's shared service (tests/conftest.py): the models are stored under names of
    # this module's own (s2-ensemble, s2-single), nothing else is read back
    return shared_server, ensemble, runs[3].map, folder


def test_sigma_layer_in_every_format_but_the_occupancy_grid(served):
    server, ensemble, terrain, folder = served
    with server.client() as client:
        assert upload_model(client, "s2-ensemble", folder).status_code == 201
        layers = {name: terrain.layer(name) for name in ("a", "b")}
        map_id = client.post("/v1/maps", json=map_json(terrain.layer("elevation"), **layers)).json()["id"]
        costmap = client.post("/v1/costmaps", json={"map_id": map_id, "model": "s2-ensemble@1"}).json()
        assert costmap["layers"] == ["mean", "sigma"]
        expected = ensemble.costmap_layers(terrain)
        link = f"/v1/costmaps/{costmap['id']}"
        mean = np.load(io.BytesIO(client.get(f"{link}?format=npy").content), allow_pickle=False)
        sigma = np.load(io.BytesIO(client.get(f"{link}?format=npy&layer=sigma").content), allow_pickle=False)
        np.testing.assert_allclose(mean, expected["mean"], rtol=1e-5)
        np.testing.assert_allclose(sigma, expected["sigma"], rtol=1e-5)
        rows = client.get(f"{link}?format=json&layer=sigma").json()["data"]
        assert rows[10][10] == pytest.approx(float(sigma[10, 10]), rel=1e-6) and rows[0][0] is None
        assert client.get(f"{link}?format=png&layer=sigma").content[:8] == b"\x89PNG\r\n\x1a\n"
        refused = client.get(f"{link}?format=occupancy_grid&layer=sigma")
        assert refused.status_code == 422 and "OccupancyGrid holds the cost" in refused.json()["detail"]
        grid = client.get(f"{link}?format=occupancy_grid").json()
        assert len(grid["data"]) == mean.size
        # the GridMap carries σ as its cost_sigma layer beside the cost
        from costmodel.ros.gridmap import gridmap_from_json

        gridmap = gridmap_from_json(client.get(f"{link}?format=grid_map").json())
        assert gridmap.channels[-2:] == ["cost", "cost_sigma"]
        np.testing.assert_allclose(gridmap.layer("cost_sigma"), sigma, rtol=1e-6)
        refused = client.get(f"{link}?format=grid_map&layer=sigma")
        assert refused.status_code == 422 and "cost_sigma" in refused.json()["detail"]
        assert client.get(f"{link}?format=npy&layer=variance").status_code == 422
        # a single model's costmap has no sigma layer: a clear 4xx naming why
        single = member_models(ensemble)[0].save(folder.parent / "single")
        assert upload_model(client, "s2-single", single).status_code == 201
        plain = client.post("/v1/costmaps", json={"map_id": map_id, "model": "s2-single@1"}).json()
        assert plain["layers"] == ["mean"]
        refused = client.get(f"/v1/costmaps/{plain['id']}?format=npy&layer=sigma")
        assert refused.status_code == 422 and "single network" in refused.json()["detail"]


def test_risk_plans_on_mean_plus_kappa_sigma(served):
    import planner
    from planner.world import GridGeometry

    server, ensemble, terrain, folder = served
    with server.client() as client:
        upload_model(client, "s2-risk", folder)
        layers = {name: terrain.layer(name) for name in ("a", "b")}
        map_id = client.post("/v1/maps", json=map_json(terrain.layer("elevation"), **layers)).json()["id"]
        height, width = terrain.shape
        start, goal = {"x": 0.5, "y": 0.5}, {"x": width * 0.075 - 0.5, "y": height * 0.075 - 0.5}
        request = {"map_id": map_id, "model": "s2-risk@1", "start": start, "goal": goal}
        expected = ensemble.costmap_layers(terrain)
        geometry = GridGeometry(0.075)
        for kappa in (0.0, 2.0):
            plan = client.post("/v1/plans", json={**request, "risk": kappa})
            assert plan.status_code == 200, plan.text
            plan = plan.json()
            world = planner.plan_world(expected["mean"], geometry, (start["x"], start["y"]), (goal["x"], goal["y"]),
                                       sigma=expected["sigma"], risk=kappa)
            assert plan["risk"] == kappa and plan["cost"] == pytest.approx(world.cost, rel=1e-5)
        continuous = client.post("/v1/plans", json={**request, "risk": 2.0, "method": "ompl:rrtconnect",
                                                    "time_limit": 0.3, "seed": 1})
        assert continuous.status_code == 200 and continuous.json()["risk"] == 2.0, continuous.text
