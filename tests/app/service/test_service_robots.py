"""Custom robots end to end in a real ``terrex serve``: ``PUT /v1/robots/{name}`` with every
profile field (window in cells or metres, robot-frame windows looking ahead, mirror symmetry),
then train and transfer jobs for that robot, the profile in the model card, and heading-aware
costmaps of the result; the recipe's options and ensembles in train jobs."""

from __future__ import annotations

from dataclasses import replace

import pytest
from tests.testkit.service import assert_problem
from tests.testkit.service import Server, upload_model, upload_runs, wait_for_job

from costmodel import read_run, write_run
from costmodel.learn.recipe import DEFAULT_RECIPE

HUSKY = {"kind": "wheeled", "window": "0.6m", "channels": ["elevation"], "cost_methods": ["velocity", "slope"],
         "default_cost": "velocity", "footprint": [0.55, 0.45], "mass": 50.0, "resolution": 0.075,
         "window_frame": "robot", "window_ahead": "0.15m", "mirror_symmetric": False}


@pytest.fixture(scope="module")
def server(tmp_path_factory):
    # an ensemble job's members one after the other in its worker (the product's default trains
    # them in two spawned processes, each importing torch: ~4 CPU-s apiece for two 1-epoch members;
    # that pool is costmodel.learn.ensembles', tested in tests/costmodel/test_ensemble.py)
    # (nothing here plans: the planner's kernels are not loaded at its start, TERREX_WARM_UP=0)
    server = Server(tmp_path_factory.mktemp("robots") / "data", env={"TERREX_ENSEMBLE_WORKERS": "1"}, warm_up=False).start()
    yield server
    server.stop()


@pytest.fixture(scope="module")
def husky_runs(sim_run_files, tmp_path_factory):
    """Simulated scarab2 runs relabelled as the custom robot's own recordings."""
    out = tmp_path_factory.mktemp("husky")
    return [write_run(out / f"husky-{k}.h5", replace(read_run(path), robot="husky"))
            for k, path in enumerate(sim_run_files["scarab2"])]


def test_put_robot_checks_the_profile(server):
    with server.client() as client:
        created = client.put("/v1/robots/husky", json=HUSKY)
        assert created.status_code in (200, 201), created.text
        profile = created.json()
        assert (profile["window"], profile["window_m"]) == (8, pytest.approx(0.6))
        assert (profile["window_frame"], profile["window_ahead"], profile["mirror_symmetric"]) == ("robot", 2, False)
        assert not profile["builtin"] and client.get("/v1/robots/spot").json()["builtin"]
        cells = client.put("/v1/robots/husky", json={**HUSKY, "window": 8, "window_ahead": 2}).json()
        assert cells["window"] == 8 and cells["window_ahead"] == 2
        # bad profiles: problems naming the field, the stored profile kept
        for bad, field in (({"window": "0.61m"}, "window"), ({"window": 6}, "footprint"),
                           ({"window_ahead": "2m"}, "window_ahead"), ({"window_frame": "map"}, "window_ahead"),
                           ({"footprint": [0.55, -1]}, "footprint")):
            problem = client.put("/v1/robots/husky", json={**HUSKY, **bad})
            assert problem.status_code == 422, (bad, problem.text)
            assert field in problem.text, (bad, problem.text)
        assert_problem(client.put("/v1/robots/husky", json={**HUSKY, "window": "big"}), 422, "validation")
        assert client.get("/v1/robots/husky").json()["window_ahead"] == 2
        # a built-in robot's profile is fixed; its default model may move
        spot = {"kind": "quadruped", "channels": ["elevation"], "cost_methods": ["angle"], "footprint": [1.1, 0.5]}
        moved = client.put("/v1/robots/spot", json={**spot, "default_model": "spot-v2@default"})
        assert moved.status_code == 200 and moved.json()["default_model"] == "spot-v2@default"
        fixed = assert_problem(client.put("/v1/robots/spot", json={**spot, "window": 20}), 422)
        assert "built-in" in fixed["detail"] and "window" in fixed["detail"]


def test_custom_robot_trains_and_transfers_as_jobs(server, husky_runs, model_dirs, sim_run_files):
    with server.client() as client:
        assert client.put("/v1/robots/husky", json=HUSKY).status_code in (200, 201)
        datasets = upload_runs(client, husky_runs)
        response = client.post("/v1/jobs", json={"kind": "train", "robot": "husky", "datasets": datasets[:1],
                                                 "val_datasets": datasets[1:], "epochs": 2, "patience": 0,
                                                 "weight_decay": 0.0, "loss": "mape", "fallback": "none",
                                                 "augmentation": False})
        assert response.status_code == 202, response.text
        spec = response.json()["spec"]
        assert spec["profile"]["window_frame"] == "robot" and spec["recipe"]["loss"] == "mape"
        assert spec["recipe"]["patience"] is None and spec["recipe"]["augmentation"] is None
        job = wait_for_job(client, response.headers["location"], 300)
        assert job["state"] == "succeeded", job
        card = client.get(f"/v1/models/husky/versions/{job['result']['version']}/card").json()
        assert card["robot"] == "husky" and card["robot_profile"]["window_ahead"] == 2
        assert card["robot_profile"]["mirror_symmetric"] is False and card["training"]["epochs_run"] == 2
        # the robot-frame model gives heading bins
        map_id = client.post("/v1/maps", files={"file": ("m.h5", husky_runs[0].read_bytes())}).json()["id"]
        costmap = client.post("/v1/costmaps", json={"map_id": map_id, "model": job["result"]["model"]}).json()
        assert costmap["robot"] == "husky" and costmap["headings"] == card["headings"] > 1
        assert client.post("/v1/costmaps", json={"map_id": map_id, "robot": "husky"}).status_code == 404  # no default
        # a transfer to the custom robot, from an uploaded teacher
        assert upload_model(client, "spot-teacher", model_dirs["spot"]).status_code == 201
        transfer = client.post("/v1/jobs", json={"kind": "transfer", "robot": "husky", "datasets": datasets,
                                                 "teacher": "spot-teacher", "frozen": 4, "epochs": 2,
                                                 "name": "husky-from-spot"})
        assert transfer.status_code == 202, transfer.text
        job = wait_for_job(client, transfer.headers["location"], 300)
        assert job["state"] == "succeeded", job
        card = client.get("/v1/models/husky-from-spot/versions/1/card").json()
        assert card["robot_profile"]["name"] == "husky" and card["lineage"]["teacher"]
        # refused before queueing: another robot's runs, a cost the robot has not, options of train jobs
        spot_runs = upload_runs(client, sim_run_files["spot"][:1])
        base = {"kind": "train", "robot": "husky", "datasets": datasets, "epochs": 1}
        other = assert_problem(client.post("/v1/jobs", json={**base, "datasets": spot_runs, "cost": "velocity"}), 422)
        assert "has no 'velocity' costs" in other["detail"]
        assert "holds runs of robot 'husky', not 'scarab2'" in assert_problem(client.post("/v1/jobs", json={
            **base, "robot": "scarab2"}), 422)["detail"]
        assert "robot 'husky' has no 'angle' cost" in assert_problem(client.post("/v1/jobs", json={
            **base, "cost": "angle"}), 422)["detail"]
        assert "weight_decay applies to train jobs" in client.post("/v1/jobs", json={
            **base, "kind": "transfer", "teacher": "spot-teacher", "weight_decay": 0.1}).text
        assert_problem(client.post("/v1/jobs", json={**base, "ensemble": 17}), 422, "validation")
        assert_problem(client.post("/v1/jobs", json={**base, "ensemble": 2, "val_datasets": datasets[:1]}), 422)
        assert_problem(client.post("/v1/jobs", json={**base, "loss": "hinge"}), 422, "validation")


def test_train_job_defaults_are_the_recipe_and_ensembles_give_sigma(server, sim_run_files):
    with server.client() as client:
        datasets = upload_runs(client, sim_run_files["scarab2"])
        ensemble = client.post("/v1/jobs", json={"kind": "train", "robot": "scarab2", "datasets": datasets,
                                                 "epochs": 1, "ensemble": 2, "name": "s2-ens"})
        assert ensemble.status_code == 202, ensemble.text
        # queued behind the ensemble (one job at a time), so cancelled before a worker starts for it
        defaults = client.post("/v1/jobs", json={"kind": "train", "robot": "scarab2", "datasets": datasets})
        assert defaults.status_code == 202
        spec = defaults.json()["spec"]
        assert spec["epochs"] == DEFAULT_RECIPE.epochs == 300 and spec["recipe"]["lr"] == DEFAULT_RECIPE.lr
        assert spec["recipe"]["weight_decay"] == DEFAULT_RECIPE.weight_decay
        assert client.post(f"/v1/jobs/{defaults.json()['id']}/cancel").status_code == 202
        job = wait_for_job(client, ensemble.headers["location"], 300)
        assert job["state"] == "succeeded", job
        card = client.get("/v1/models/s2-ens/versions/1/card").json()
        assert card["ensemble"]["members"] == 2 and card["robot_profile"]["name"] == "scarab2"
        map_id = client.post("/v1/maps", files={"file": ("m.h5", sim_run_files["scarab2"][0].read_bytes())}).json()["id"]
        costmap = client.post("/v1/costmaps", json={"map_id": map_id, "model": "s2-ens@1"}).json()
        assert costmap["layers"] == ["mean", "sigma"]
