"""Training and transfer jobs over HTTP: 202 + Location, progress as server-sent events, the
new model version planned with, cancel, and a SIGKILL of the service during a job."""

from __future__ import annotations

from pathlib import Path

import pytest

from tests.testkit.service import Server, first_epoch, sse_events, upload_model, upload_runs, wait_for_job, wait_for_job_to
from tests.testkit.timing import loaded_limit
from tests.testkit.waiting import wait_until


def worker_pids(job_id: str) -> list[int]:
    """Processes running ``app.worker`` for ``job_id`` (from /proc)."""
    pids = []
    for entry in Path("/proc").iterdir():
        if entry.name.isdigit():
            try:
                cmdline = (entry / "cmdline").read_bytes().split(b"\0")
            except OSError:
                continue
            if b"app.worker" in cmdline and job_id.encode() in cmdline:
                pids.append(int(entry.name))
    return pids


def plan_request(terrain, model: str) -> dict:
    width, height = terrain.size_m
    return {"model": model, "start": {"x": terrain.origin_x + 0.25 * width, "y": terrain.origin_y + 0.25 * height},
            "goal": {"x": terrain.origin_x + 0.75 * width, "y": terrain.origin_y + 0.7 * height}}


@pytest.fixture(scope="module")
def server(tmp_path_factory):
    server = Server(tmp_path_factory.mktemp("jobs") / "data").start()
    yield server
    server.stop()


def test_train_job_reports_progress_and_registers_a_version(server, sim_run_files):
    from costmodel import read_map

    with server.client() as client:
        datasets = upload_runs(client, sim_run_files["scarab2"])
        response = client.post("/v1/jobs", json={"kind": "train", "robot": "scarab2", "datasets": datasets[:1],
                                                 "val_datasets": datasets[1:], "epochs": 2, "alias": "candidate"})
        assert response.status_code == 202, response.text
        location = response.headers["location"]
        assert location == f"/v1/jobs/{response.json()['id']}" and response.json()["state"] in ("queued", "running")
        assert response.json()["spec"]["cost"] == "velocity"  # the robot's default cost

        events = sse_events(client, f"{location}/events")
        kinds = [kind for kind, _ in events]
        assert kinds[0] == "state" and kinds[-1] == "end"
        epochs = [data for kind, data in events if kind == "progress" and "epoch" in data]
        assert [p["epoch"] for p in epochs] == [1, 2] and all(p["loss"] > 0 and p["val_rmse"] > 0 for p in epochs)
        job = events[-1][1]
        assert job["state"] == "succeeded", job
        assert job["result"]["model"] == "scarab2@1" and job["progress"]["epoch"] == 2
        assert client.get("/v1/models/scarab2/versions/candidate").json()["version"] == 1

        resumed = sse_events(client, f"{location}/events?after={len(events) - 2}")
        assert len(resumed) < len(events) and resumed[-1][0] == "end"

        map_id = client.post("/v1/maps", files={"file": ("run.h5", sim_run_files["scarab2"][0].read_bytes())}).json()["id"]
        plan = client.post("/v1/plans", json={**plan_request(read_map(sim_run_files["scarab2"][0]), "scarab2@1"),
                                              "map_id": map_id})
        assert plan.status_code == 200 and plan.json()["found"] and plan.json()["model"] == "scarab2@1"
        assert job["id"] in [j["id"] for j in client.get("/v1/jobs?state=succeeded").json()["jobs"]]


def test_bad_jobs_are_refused_before_they_are_queued(server, sim_run_files):
    with server.client() as client:
        datasets = upload_runs(client, sim_run_files["spot"][:1])
        base = {"kind": "train", "robot": "spot", "datasets": datasets, "epochs": 1}
        before = len(client.get("/v1/jobs").json()["jobs"])
        assert client.post("/v1/jobs", json={**base, "datasets": ["0" * 64]}).status_code == 404
        assert "no 'velocity' cost" in client.post("/v1/jobs", json={**base, "cost": "velocity"}).json()["detail"]
        assert client.post("/v1/jobs", json={**base, "kind": "transfer"}).status_code == 422
        assert client.post("/v1/jobs", json={**base, "teacher": "scarab2@1"}).status_code == 422
        assert client.post("/v1/jobs", json={**base, "kind": "transfer", "teacher": "nobody@1"}).status_code == 404
        assert client.post("/v1/jobs", json={**base, "epochs": 0}).status_code == 422
        assert client.post("/v1/jobs", json={**base, "kind": "seed"}).status_code == 422
        assert len(client.get("/v1/jobs").json()["jobs"]) == before  # none was queued
        failing = client.post("/v1/jobs", json={**base, "channels": ["elevation", "no_such_layer"]})
        assert failing.status_code == 202
        job = wait_for_job(client, failing.headers["location"], 120)
        assert job["state"] == "failed" and "no_such_layer" in job["error"]


def test_cancel_stops_the_worker(server, sim_run_files):
    with server.client() as client:
        datasets = upload_runs(client, sim_run_files["scarab2"])
        location = client.post("/v1/jobs", json={"kind": "train", "robot": "scarab2", "datasets": datasets,
                                                 "epochs": 500}).headers["location"]
        job_id = location.rsplit("/", 1)[1]
        queued = client.post("/v1/jobs", json={"kind": "train", "robot": "scarab2", "datasets": datasets, "epochs": 1})
        wait_for_job_to(client, location, first_epoch, "its first epoch")
        assert client.get(queued.headers["location"]).json()["state"] == "queued"  # one job at a time
        assert client.post(f"{queued.headers['location']}/cancel").json()["state"] == "cancelled"
        assert worker_pids(job_id)
        cancel = client.post(f"{location}/cancel")
        assert cancel.status_code == 202 and cancel.json()["cancel_requested"]
        job = wait_for_job(client, location, 60)
        assert job["state"] == "cancelled" and job["progress"]["epoch"] < 500
        wait_until(lambda: not worker_pids(job_id), loaded_limit(30), "the worker to exit")
        assert client.post(f"{location}/cancel").status_code == 409


def test_sigkill_during_a_job_loses_nothing_and_the_job_finishes(server, sim_run_files, model_dirs):
    # the module's server, killed and started again on its data (the tests after this one use it
    # as restarted): what this test stored is there after the restart, whatever the others stored
    with server.client() as client:
        assert upload_model(client, "spot", model_dirs["spot"]).status_code == 201
        datasets = upload_runs(client, sim_run_files["scarab2"])
        map_id = client.post("/v1/maps", files={"file": ("m.h5", sim_run_files["scarab2"][0].read_bytes())}).json()["id"]
        # long enough that it cannot finish between its first epoch and the kill
        location = client.post("/v1/jobs", json={"kind": "train", "robot": "scarab2", "datasets": datasets[:1],
                                                 "epochs": 40, "name": "killed-during-training"}).headers["location"]
        job_id = location.rsplit("/", 1)[1]
        wait_for_job_to(client, location, first_epoch, "its first epoch")
    server.kill()
    wait_until(lambda: not worker_pids(job_id), loaded_limit(30), "the orphaned worker to die with the service")

    server.start()
    with server.client() as client:
        job = client.get(location).json()
        assert job["state"] in ("queued", "running") and job["attempt"] >= 1
        job = wait_for_job(client, location, 300)
        assert job["state"] == "succeeded" and job["attempt"] == 2, job
        states = [data.get("state") for kind, data in sse_events(client, f"{location}/events") if kind == "state"]
        assert states[:4] == ["queued", "running", "queued", "running"] and states[-1] == "succeeded"
        assert client.get(f"/v1/maps/{map_id}").status_code == 200
        assert set(datasets) <= {d["id"] for d in client.get("/v1/datasets").json()["datasets"]}
        assert client.get("/v1/models/spot/versions/1").status_code == 200
        # one version, not one per attempt
        assert client.get("/v1/models/killed-during-training").json()["latest"] == 1


def test_transfer_job_from_a_residual_teacher(server, sim_run_files, tmp_path):
    """Spot's default (terrex-residual-v1) as the teacher: the student is a residual model whose
    linear part is refitted on the student's runs (docs/transfer.md)."""
    from costmodel import read_run, train

    spot = [read_run(path) for path in sim_run_files["spot"]]
    teacher = train(spot[:1], robot="spot", cost="angle", epochs=1, val_runs=spot[1:])
    assert teacher.card["architecture"]["id"] == "terrex-residual-v1"
    with server.client() as client:
        assert upload_model(client, "spot-residual", teacher.save(tmp_path / "teacher")).status_code == 201
        datasets = upload_runs(client, sim_run_files["scarab2"])
        response = client.post("/v1/jobs", json={"kind": "transfer", "robot": "scarab2", "cost": "slope",
                                                 "datasets": datasets, "teacher": "spot-residual", "frozen": 8,
                                                 "epochs": 1, "name": "scarab2-from-residual"})
        assert response.status_code == 202, response.text
        job = wait_for_job(client, response.headers["location"], 300)
        assert job["state"] == "succeeded", job
        card = client.get("/v1/models/scarab2-from-residual/versions/1/card").json()
        assert card["architecture"]["id"] == "terrex-residual-v1" and card["architecture"]["linear"]["footprint"] == [0.55, 0.55]
        assert card["lineage"]["teacher"]["architecture"] == "terrex-residual-v1"
        assert card["lineage"]["linear"]["cost_method"] == "slope" and card["lineage"]["frozen_layers"] == 8


def test_transfer_job_from_an_uploaded_teacher(server, sim_run_files, model_dirs):
    from costmodel import read_map

    with server.client() as client:
        assert upload_model(client, "spot-teacher", model_dirs["spot"]).status_code == 201
        datasets = upload_runs(client, sim_run_files["scarab2"])
        response = client.post("/v1/jobs", json={"kind": "transfer", "robot": "scarab2", "datasets": datasets,
                                                 "teacher": "spot-teacher", "frozen": 4, "epochs": 2,
                                                 "name": "scarab2-from-spot"})
        assert response.status_code == 202, response.text
        assert response.json()["spec"]["teacher"] == "spot-teacher@1"  # pinned at submit time
        job = wait_for_job(client, response.headers["location"], 300)
        assert job["state"] == "succeeded", job
        model = job["result"]["model"]
        assert model == "scarab2-from-spot@1"
        card = client.get("/v1/models/scarab2-from-spot/versions/1/card").json()
        assert card["robot"] == "scarab2" and card["lineage"]["teacher"]
        terrain = read_map(sim_run_files["scarab2"][0])
        map_id = client.post("/v1/maps", files={"file": ("m.h5", sim_run_files["scarab2"][0].read_bytes())}).json()["id"]
        plan = client.post("/v1/plans", json={**plan_request(terrain, model), "map_id": map_id})
        assert plan.status_code == 200 and plan.json()["found"] and plan.json()["model"] == model
