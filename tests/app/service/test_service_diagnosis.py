"""The service's diagnosis settings against a real ``terrex serve``: a plan's spans in a
``Server-Timing`` header (``TERREX_SERVER_TIMING=1``, none without it), and the event loop's
watch (``TERREX_LOOP_WATCH_FILE``: what delayed the loop, written at the server's stop); and the
list and record routes that now answer from a work thread give the same JSON as before."""

from __future__ import annotations

import json
import time

import httpx
import numpy as np
import pytest

from app.service.settings import Settings
from costmodel.core.errors import TerrexError
from tests.testkit.service import Server, map_json
from tests.testkit.timing import loaded_limit

SPANS = ("app", "body", "to_thread", "parse", "lookups", "load", "plan", "encode", "to_loop")


def plan_body() -> dict:
    elevation = np.random.default_rng(3).random((40, 40)) * 0.05
    return {"map": map_json(elevation), "robot": "spot", "model": "builtin:geometric",
            "start": {"x": 0.3, "y": 0.3}, "goal": {"x": 2.6, "y": 2.4}}


def server_timing(header: str) -> dict[str, float]:
    """``name;dur=ms, ...`` → {name: ms}."""
    spans = {}
    for item in header.split(","):
        name, _, duration = item.strip().partition(";dur=")
        spans[name] = float(duration)
    return spans


@pytest.fixture(scope="module")
def watched(tmp_path_factory):
    folder = tmp_path_factory.mktemp("diagnosis")
    report = folder / "loop-watch.json"
    server = Server(folder / "data", env={"TERREX_SERVER_TIMING": "1", "TERREX_LOOP_WATCH_FILE": str(report)}).start()
    try:
        yield server, report
    finally:
        server.stop()


def test_a_plans_spans_are_in_its_server_timing_header(watched):
    server, _ = watched
    with server.client() as client:
        body = plan_body()
        client.post("/v1/plans", json=body).raise_for_status()  # the costmap is computed and cached
        began = time.perf_counter()
        answer = client.post("/v1/plans", json=body)
        latency_ms = (time.perf_counter() - began) * 1000
    assert answer.status_code == 200, answer.text
    spans = server_timing(answer.headers["server-timing"])
    assert tuple(spans) == SPANS
    assert all(ms >= 0 for ms in spans.values())
    assert sum(spans.values()) <= latency_ms  # the spans are the server's part of what the client waited
    assert spans["plan"] >= 1000 * answer.json()["stats"]["seconds"] * 0.99  # the search is inside the plan


def test_without_the_setting_there_is_no_server_timing(shared_server):
    # the session's shared service has the default settings; the plan's map is inline (nothing stored)
    with shared_server.client() as client:
        answer = client.post("/v1/plans", json=plan_body())
    assert answer.status_code == 200, answer.text
    assert "server-timing" not in answer.headers


def test_lists_and_records_answer_as_their_schemas(watched):
    server, _ = watched
    with server.client() as client:
        made = client.post("/v1/maps", json=map_json(np.zeros((8, 8)))).json()
        listed = client.get("/v1/maps")
        one = client.get(f"/v1/maps/{made['id']}")
        datasets = client.get("/v1/datasets")
        missing = client.get(f"/v1/maps/{'0' * 64}")
    assert listed.status_code == 200 and listed.headers["content-type"] == "application/json"
    assert made in listed.json()["maps"]
    assert one.status_code == 200 and one.json() == made
    assert datasets.status_code == 200 and datasets.json() == {"datasets": []}
    assert missing.status_code == 404 and missing.headers["content-type"] == "application/problem+json"


def test_the_loop_watch_writes_what_delayed_the_loop_at_the_stop(tmp_path):
    report = tmp_path / "watch.json"
    # asyncio's loop: its callbacks are Python objects, timed one by one (uvloop's are not)
    server = Server(tmp_path / "data", env={"TERREX_LOOP_WATCH_FILE": str(report),
                                            "TERREX_EVENT_LOOP": "asyncio"}).start()
    try:
        for _ in range(20):  # (a request of the application: liveness is answered by the protocol, no task)
            assert httpx.get(server.url("/v1/session"), timeout=loaded_limit(30)).status_code == 200
    finally:
        server.stop()
    watch = json.loads(report.read_text())
    assert watch["event_loop"].startswith("asyncio.")
    assert watch["watched_s"] > 0 and watch["loop_thread_cpu_s"] > 0
    callbacks = {row[0]: row for row in watch["loop_callbacks_n_wall_cpu_longest_ms"]}
    assert callbacks["task RequestResponseCycle.run_asgi"][1] >= 20  # every request is one task at least
    assert isinstance(watch["numba_compiles"], dict) and isinstance(watch["loop_thread"], list)


def test_the_event_loop_setting_is_checked(monkeypatch):
    monkeypatch.setenv("TERREX_EVENT_LOOP", "trio")
    with pytest.raises(TerrexError, match="TERREX_EVENT_LOOP must be one of auto, uvloop, asyncio"):
        Settings.from_env()
    monkeypatch.setenv("TERREX_EVENT_LOOP", "asyncio")
    assert Settings.from_env().event_loop == "asyncio"
