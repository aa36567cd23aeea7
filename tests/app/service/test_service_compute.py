"""Scoring and PNG renders run in the service's compute worker processes (app/service/compute.py),
in a real ``terrex serve``: the work happens there and not in the service's process, its errors
come back as the same problem details, a killed worker is replaced, and with
``TERREX_COMPUTE_PROCESSES=0`` the work threads do it as before."""

from __future__ import annotations

import os
import signal
from pathlib import Path

import numpy as np
import pytest
from scipy.ndimage import gaussian_filter
from tests.testkit.processes import descendants, name
from tests.testkit.readiness import start_state, wait_warm
from tests.testkit.service import Server, assert_problem, map_json, npy
from tests.testkit.timing import loaded_limit
from tests.testkit.waiting import wait_until

from app.service.compute import PROCESS_NAME
from costmodel import TerrainMap
from costmodel.model.geometric import GeometricModel

GEOMETRIC = {"model": "builtin:geometric", "robot": "spot"}


def spawned_children(pid: int) -> list[int]:
    """The service's compute workers: the processes below ``pid`` named ``terrex-compute``
    (forked from the forkserver, whose other children are the parse workers; OMPL's workers
    start with the first OMPL plan)."""
    return [child for child in descendants(pid) if name(child) == PROCESS_NAME]


def cpu_s(pid: int) -> float:
    """User + system CPU time of process ``pid`` so far, s."""
    fields = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()
    return (int(fields[11]) + int(fields[12])) / os.sysconf("SC_CLK_TCK")


def has_matplotlib(pid: int) -> bool:
    return "matplotlib" in Path(f"/proc/{pid}/maps").read_text()


def elevation(seed: int, side: int = 300) -> np.ndarray:
    return gaussian_filter(np.random.default_rng(seed).standard_normal((side, side)), 4)


@pytest.fixture(scope="module")
def server(tmp_path_factory):
    """A service of its own (a test kills one of its workers), once its warm-up has ended (its
    compute workers' start among its steps: readiness says when, or which step failed) and both
    workers are there."""
    server = Server(tmp_path_factory.mktemp("compute") / "data", env={"TERREX_COMPUTE_PROCESSES": "2"}).start()
    wait_warm(server)
    # (the warm-up's step returns once both workers have warmed: named, so seen at once)
    wait_until(lambda: len(spawned_children(server.process.pid)) == 2, loaded_limit(10),
               "the service's two compute workers", describe=lambda: start_state(server), max_interval_s=0.5)
    yield server
    server.stop()


def post_costmaps(client, seeds) -> list[dict]:
    answers = []
    for seed in seeds:
        made = client.post("/v1/maps", json=map_json(elevation(seed)))
        assert made.status_code == 201, made.text
        answer = client.post("/v1/costmaps", json={"map_id": made.json()["id"], **GEOMETRIC})
        assert answer.status_code == 201, answer.text
        answers.append(answer.json())
    return answers


def test_costmaps_are_scored_in_the_compute_workers(server, client):
    workers = spawned_children(server.process.pid)
    before = sum(cpu_s(pid) for pid in workers)
    answers = post_costmaps(client, range(4))  # ~0.06 s of CPU each on an idle machine
    assert sum(cpu_s(pid) for pid in workers) - before >= 0.1
    assert not answers[0]["cached"] and answers[0]["headings"] == 16
    expected = GeometricModel("spot").costmap(TerrainMap({"elevation": elevation(0)}, 0.075))
    np.testing.assert_allclose(npy(client.get(answers[0]["links"]["npy"])), expected, rtol=1e-6)
    again = client.post("/v1/costmaps", json={"map_id": answers[0]["map_id"], **GEOMETRIC})
    assert again.status_code == 200 and again.json()["cached"] and again.json()["id"] == answers[0]["id"]


def test_pngs_are_drawn_in_the_compute_workers(server, client):
    (info,) = post_costmaps(client, [10])
    response = client.get(info["links"]["png"])
    assert response.status_code == 200 and response.headers["content-type"] == "image/png"
    assert response.content.startswith(b"\x89PNG")
    assert any(has_matplotlib(pid) for pid in spawned_children(server.process.pid))
    assert not has_matplotlib(server.process.pid)


def test_errors_of_a_worker_are_problem_details(server, client):
    assert_problem(client.post("/v1/costmaps", json={"map_id": "0" * 64, **GEOMETRIC}), 404, "not-found")
    invalid = assert_problem(client.post("/v1/costmaps", json={"map_id": 5, "robot": "spot"}), 422, "validation")
    assert invalid["errors"] and invalid["errors"][0]["loc"][0] == "body"
    (info,) = post_costmaps(client, [11])
    assert_problem(client.post("/v1/costmaps", json={"map_id": info["map_id"], "robot": "nobody"}), 404)
    assert_problem(client.post("/v1/costmaps", json={"map_id": info["map_id"], **GEOMETRIC, "heading": 99}),
                   422, "invalid-input")


def test_a_killed_worker_is_replaced(server, client):
    made = client.post("/v1/maps", json=map_json(elevation(20)))
    victim = spawned_children(server.process.pid)[0]
    os.kill(victim, signal.SIGKILL)
    wait_until(lambda: victim not in spawned_children(server.process.pid), loaded_limit(30), "the killed worker gone")

    def scored():
        answer = client.post("/v1/costmaps", json={"map_id": made.json()["id"], **GEOMETRIC})
        if answer.status_code == 503:  # the task that met the broken pool: retry, as Retry-After says
            assert_problem(answer, 503, "worker-lost")
            assert answer.headers["retry-after"]
            return None
        assert answer.status_code == 201, answer.text
        return answer.json()

    assert wait_until(scored, loaded_limit(120), "a costmap after a worker's death", interval_s=0.5)
    wait_until(lambda: len(spawned_children(server.process.pid)) >= 1, loaded_limit(60), "a compute worker again")


@pytest.fixture()
def threads_only(shared_server, tmp_path):
    """A service without compute processes: the session's shared one (a test server scores in its
    work threads: ``TERREX_COMPUTE_PROCESSES=0``; its costmaps here are of this test's own maps),
    or one of its own where the variable was set otherwise from outside."""
    if shared_server.env.get("TERREX_COMPUTE_PROCESSES") == "0":
        yield shared_server
        return
    server = Server(tmp_path / "data", env={"TERREX_COMPUTE_PROCESSES": "0"}).start()
    yield server
    server.stop()


def test_without_compute_processes_the_work_threads_score(threads_only):
    import httpx

    with httpx.Client(base_url=threads_only.base, timeout=loaded_limit(120)) as client:
        (info,) = post_costmaps(client, [30])
        assert client.get(info["links"]["png"]).status_code == 200
        assert_problem(client.post("/v1/costmaps", json={"map_id": "0" * 64, **GEOMETRIC}), 404, "not-found")
    assert spawned_children(threads_only.process.pid) == []
    assert has_matplotlib(threads_only.process.pid)


def test_a_costmap_computed_again_under_its_id_is_drawn_anew(tmp_path):
    """A costmap deleted and computed again under its id with other values (a robot's profile
    or a model version replaced; here another process of the store) gets a new PNG: the worker
    that drew the old one, which never heard of the delete, holds it under the old creation."""
    import httpx
    from tests.testkit.costmaps import stored_costmap

    from app.store import Store

    shape = (40, 60)
    store = Store(tmp_path / "data")
    map_id = store.add_map(TerrainMap({"elevation": np.zeros(shape, dtype=np.float32)}, 0.1), "json")[0].id
    rising = np.linspace(1.0, 3.0, shape[0] * shape[1], dtype=np.float32).reshape(shape)
    costmap_id = stored_costmap(store, map_id, "spot", {"mean": rising}, 0.1)
    store.db.close()
    server = Server(tmp_path / "data", env={"TERREX_COMPUTE_PROCESSES": "1"}).start()  # one worker draws both
    try:
        with httpx.Client(base_url=server.base, timeout=loaded_limit(120)) as client:
            png = f"/v1/costmaps/{costmap_id}?format=png"
            first = client.get(png)
            assert first.status_code == 200 and first.content.startswith(b"\x89PNG")
            assert client.delete(f"/v1/costmaps/{costmap_id}").status_code == 204
            writer = Store(tmp_path / "data")
            assert stored_costmap(writer, map_id, "spot", {"mean": rising[::-1].copy()}, 0.1) == costmap_id
            writer.db.close()
            again = client.get(png)
            assert again.status_code == 200 and again.content.startswith(b"\x89PNG")
            assert again.content != first.content
            assert client.get(png).content == again.content  # and kept
    finally:
        server.stop()
