"""Demo seeding on a first start: liveness at once, readiness when the demo models exist, a
second start finds them (no new training); and the heading-aware default it trains for scarab2
(``terrex-fourier-v1`` for velocity, costmodel.learn.recipe), whose costmap gives every heading
bin (``heading=all``) as the model does, and a plan with a heading runs on its bins.

One seeding server for both (each seed job is a worker process importing torch, and the demo
runs are simulated in it: a second seeding server cost ~20 CPU-s)."""

from __future__ import annotations

import pytest

from tests.testkit.heading_checks import check_served_heading_default
from tests.testkit.service import Server, polled
from tests.testkit.timing import loaded_limit
from tests.testkit.waiting import wait_until

from costmodel.model.fourier import FOURIER_ID

# 12 epochs: with fewer, scarab2's network is no better than the constant, which the training's
# fall-back then keeps (it has no heading); 2 runs: fewer than the product's 4, kept as they are
SEEDING = {"TERREX_SEED_RUNS": "2", "TERREX_SEED_EPOCHS": "12"}


@pytest.fixture(scope="module")
def seeding(tmp_path_factory):
    """A first start of a seeding server, and its answers right after it came up (before any
    test waits for the seed jobs): live, ready, the seed jobs."""
    server = Server(tmp_path_factory.mktemp("seed") / "data", seed=True, env=SEEDING).start()
    with server.client() as client:
        first = {"live": client.get("/v2/health/live").status_code, "ready": client.get("/v2/health/ready"),
                 "seeds": client.get("/v1/jobs?kind=seed").json()["jobs"]}
    yield server, first
    server.stop()


def wait_for_seeding(server: Server) -> None:
    """Until readiness says every demo robot has its default model; no seed job may fail meanwhile."""
    with server.client() as client:
        def seeded() -> bool:
            if polled(client, "/v2/health/ready").status_code == 200:
                return True
            failed = [job for job in polled(client, "/v1/jobs?kind=seed").json()["jobs"] if job["state"] == "failed"]
            assert not failed, failed
            return False

        wait_until(seeded, loaded_limit(300), "demo seeding", interval_s=0.5,
                   describe=lambda: client.get("/v2/health/ready").json())


def test_first_start_seeds_demo_models_second_start_is_instant(seeding):
    server, first = seeding
    assert first["live"] == 200
    assert first["ready"].status_code == 503 and first["ready"].json()["ready"] is False
    assert set(first["ready"].json()["seeding"]) == {"scarab2", "spot"}
    assert len(first["seeds"]) == 2
    wait_for_seeding(server)
    with server.client() as client:
        ready = client.get("/v2/health/ready").json()
        assert ready["seeding"] == {"scarab2": {"state": "ready", "model": "scarab2@1"},
                                    "spot": {"state": "ready", "model": "spot@1"}}
        assert client.get("/v1/robots/spot").json()["default_model_resolved"] == "spot@1"
        assert len(client.get("/v1/datasets").json()["datasets"]) == 4  # the simulated demo runs

    server.stop()
    server.start()  # the module's server again, as the next test may use it
    with server.client() as client:
        assert client.get("/v2/health/ready").status_code == 200
        assert len(client.get("/v1/jobs?kind=seed").json()["jobs"]) == 2


def test_a_heading_aware_default_model_serves_costmaps_and_plans(seeding, sim_run_files):
    server, _ = seeding
    wait_for_seeding(server)
    with server.client() as client:
        version = client.get("/v1/models/scarab2/versions/1").json()
        card = version.get("card", version)
        assert card["architecture"]["id"] == FOURIER_ID and card["headings"] == 16
        check_served_heading_default(client, "scarab2", sim_run_files["scarab2"][0])
