"""Spot's default model inside a running ``terrex serve``: a training job with no architecture
named trains ``terrex-residual-v1`` for Spot's angle cost (costmodel.learn.recipe), its costmap
gives every heading bin (``heading=all``) as the model does, a bin and the least agree with
them, and a plan runs on its bins."""

from __future__ import annotations

from tests.testkit.heading_checks import check_served_heading_default
from tests.testkit.service import Server, upload_runs, wait_for_job

from costmodel.model.linear_head import RESIDUAL_ID


def test_spots_default_model_serves_heading_costmaps_and_plans(tmp_path, sim_run_files):
    server = Server(tmp_path / "data").start()
    try:
        with server.client() as client:
            datasets = upload_runs(client, sim_run_files["spot"])
            job = client.post("/v1/jobs", json={"kind": "train", "robot": "spot", "datasets": datasets[:1],
                                                "val_datasets": datasets[1:], "epochs": 2, "alias": "default"})
            assert job.status_code == 202, job.text
            done = wait_for_job(client, job.headers["location"])
            assert done["state"] == "succeeded", done
            version = client.get("/v1/models/spot/versions/1").json()
            card = version.get("card", version)
            assert card["architecture"]["id"] == RESIDUAL_ID and card["headings"] == 16
            check_served_heading_default(client, "spot", sim_run_files["spot"][0])
    finally:
        server.stop()
