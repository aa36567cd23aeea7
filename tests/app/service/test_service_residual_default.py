"""Spot's default model inside a running ``terrex serve``: a training job with no architecture
named trains ``terrex-residual-v1`` for Spot's angle cost (costmodel.learn.recipe), its costmap
gives every heading bin (``heading=all``) as the model does, a bin and the least agree with
them, and a plan runs on its bins."""

from __future__ import annotations

import numpy as np
from tests.testkit.service import Server, npy, upload_runs, wait_for_job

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
            path = sim_run_files["spot"][0]
            map_id = client.post("/v1/maps", files={"file": (path.name, path.read_bytes())}).json()["id"]
            made = client.post("/v1/costmaps", json={"map_id": map_id, "robot": "spot"})
            assert made.status_code == 201, made.text
            info = made.json()
            assert info["model"] == "spot@1" and info["headings"] == 16
            link = f"/v1/costmaps/{info['id']}"
            every = npy(client.get(f"{link}?format=npy&heading=all"))
            least = npy(client.get(f"{link}?format=npy"))
            assert every.shape == (16, *least.shape)
            scored = np.isfinite(least)
            assert scored.mean() > 0.5
            np.testing.assert_allclose(least[scored], every.min(axis=0)[scored], rtol=1e-6)
            assert not np.allclose(every[0][scored], every[4][scored])      # the costs see the heading
            np.testing.assert_allclose(npy(client.get(f"{link}?format=npy&heading=4")), every[4], rtol=1e-6)
            rows, cols = np.nonzero(scored)
            pick = np.random.default_rng(0).choice(rows.size, 2, replace=False)
            start, goal = ({"x": (cols[k] + 0.5) * 0.075, "y": (rows[k] + 0.5) * 0.075} for k in pick)
            plan = client.post("/v1/plans", json={"map_id": map_id, "robot": "spot", "start": start, "goal": goal,
                                                  "unknown_cost": 10})
            assert plan.status_code == 200, plan.text
            assert plan.json()["headings"] == 16 and plan.json()["model"] == "spot@1"
    finally:
        server.stop()
