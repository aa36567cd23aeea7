"""Demo seeding on a first start: liveness at once, readiness when the demo models exist,
and a second start finds them (no new training)."""

from __future__ import annotations

import time

from tests.testkit.service import Server


def test_first_start_seeds_demo_models_second_start_is_instant(tmp_path):
    tiny = {"TERREX_SEED_RUNS": "2", "TERREX_SEED_EPOCHS": "1"}
    server = Server(tmp_path / "data", seed=True, env=tiny).start()
    try:
        with server.client() as client:
            assert client.get("/v2/health/live").status_code == 200
            first = client.get("/v2/health/ready")
            assert first.status_code == 503 and first.json()["ready"] is False
            assert set(first.json()["seeding"]) == {"scarab2", "spot"}
            seeds = client.get("/v1/jobs?kind=seed").json()["jobs"]
            assert len(seeds) == 2
            deadline = time.monotonic() + 240
            while client.get("/v2/health/ready").status_code != 200:
                assert time.monotonic() < deadline, client.get("/v2/health/ready").json()
                failed = [job for job in client.get("/v1/jobs?kind=seed").json()["jobs"] if job["state"] == "failed"]
                assert not failed, failed
                time.sleep(0.5)
            ready = client.get("/v2/health/ready").json()
            assert ready["seeding"] == {"scarab2": {"state": "ready", "model": "scarab2@1"},
                                        "spot": {"state": "ready", "model": "spot@1"}}
            assert client.get("/v1/robots/spot").json()["default_model_resolved"] == "spot@1"
            assert len(client.get("/v1/datasets").json()["datasets"]) == 4  # the simulated demo runs
    finally:
        server.stop()

    server.start()
    try:
        with server.client() as client:
            assert client.get("/v2/health/ready").status_code == 200
            assert len(client.get("/v1/jobs?kind=seed").json()["jobs"]) == 2
    finally:
        server.stop()
