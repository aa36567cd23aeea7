"""The heading-aware default model inside a running ``terrex serve``: demo seeding trains
scarab2's default (``terrex-fourier-v1`` for velocity, costmodel.learn.recipe), its costmap
gives every heading bin (``heading=all``) as the model does, and a plan with a heading runs
on its bins."""

from __future__ import annotations


import numpy as np
from tests.testkit.service import Server, npy
from tests.testkit.waiting import wait_until

from costmodel.model.fourier import FOURIER_ID


def test_a_heading_aware_default_model_serves_costmaps_and_plans(tmp_path, sim_run_files):
    tiny = {"TERREX_SEED_RUNS": "2", "TERREX_SEED_EPOCHS": "12"}  # fewer: no better than the constant, kept as it
    server = Server(tmp_path / "data", seed=True, env=tiny).start()
    try:
        with server.client() as client:
            wait_until(lambda: client.get("/v2/health/ready").status_code == 200, timeout_s=300,
                       what="demo seeding", interval_s=0.5)
            version = client.get("/v1/models/scarab2/versions/1").json()
            card = version.get("card", version)
            assert card["architecture"]["id"] == FOURIER_ID and card["headings"] == 16
            path = sim_run_files["scarab2"][0]
            map_id = client.post("/v1/maps", files={"file": (path.name, path.read_bytes())}).json()["id"]
            made = client.post("/v1/costmaps", json={"map_id": map_id, "robot": "scarab2"})
            assert made.status_code == 201, made.text
            info = made.json()
            assert info["model"] == "scarab2@1" and info["headings"] == 16
            link = f"/v1/costmaps/{info['id']}"
            every = npy(client.get(f"{link}?format=npy&heading=all"))
            least = npy(client.get(f"{link}?format=npy"))
            assert every.shape == (16, *least.shape)
            scored = np.isfinite(least)
            assert scored.mean() > 0.5
            np.testing.assert_allclose(least[scored], every.min(axis=0)[scored], rtol=1e-6)
            assert not np.allclose(every[0][scored], every[4][scored])      # the costs see the heading
            one = npy(client.get(f"{link}?format=npy&heading=4"))
            np.testing.assert_allclose(one, every[4], rtol=1e-6)
            rows, cols = np.nonzero(scored)
            pick = np.random.default_rng(0).choice(rows.size, 2, replace=False)
            start, goal = ({"x": (cols[k] + 0.5) * 0.075, "y": (rows[k] + 0.5) * 0.075} for k in pick)
            plan = client.post("/v1/plans", json={"map_id": map_id, "robot": "scarab2", "start": start, "goal": goal,
                                                  "unknown_cost": 10})
            assert plan.status_code == 200, plan.text
            answer = plan.json()
            assert answer["headings"] == 16 and answer["model"] == "scarab2@1"
    finally:
        server.stop()
