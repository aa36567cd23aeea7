"""The heading-aware default model inside a running ``terrex serve``: demo seeding trains
scarab2's default (``terrex-fourier-v1`` for velocity, costmodel.learn.recipe), its costmap
gives every heading bin (``heading=all``) as the model does, and a plan with a heading runs
on its bins."""

from __future__ import annotations


from tests.testkit.heading_checks import check_served_heading_default
from tests.testkit.service import Server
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
            check_served_heading_default(client, "scarab2", sim_run_files["scarab2"][0])
    finally:
        server.stop()
