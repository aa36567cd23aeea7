"""The parse workers' limits against a real ``terrex serve`` with small ones: an upload that takes
more CPU time, more memory or more wall-clock time than a parse may is a 413 naming it, a
worker that dies under an upload is a 422, and each time the worker is replaced and the next
upload is stored as if nothing happened; the server's own memory and liveness are untouched."""

from __future__ import annotations

import base64
import json
import os
import signal
from concurrent.futures import ThreadPoolExecutor

import numpy as np
import pytest

from tests.testkit.timing import loaded_limit
from tests.testkit.waiting import wait_until
from tests.testkit.measured import Server, assert_refused, measure, serving
from tests.testkit.processes import alive, descendants, name, parent
from tests.testkit.readiness import start_state

from app.service.compute import PROCESS_NAME

SMALL_MAP = {"resolution": 0.075, "layers": {"elevation": (np.arange(64).reshape(8, 8) * 0.01).tolist()}}


def nested_rows(side: int) -> bytes:
    """A native JSON map of ``side``² nested values (costly to parse, legitimate)."""
    row = "[" + ",".join(f"{0.001 * k:.3f}" for k in range(side)) + "]"
    return ('{"resolution": 0.1, "layers": {"elevation": [' + ",".join([row] * side) + "]}}").encode()


def post_json(body: bytes):
    return lambda client: client.post("/v1/maps", content=body, headers={"Content-Type": "application/json"})


def parse_workers(server: Server) -> list[int]:
    """The server's parse workers: the children of its forkserver but its compute workers
    (named ``terrex-compute``)."""
    return [pid for pid in descendants(server.process.pid)
            if parent(pid) not in (None, server.process.pid) and name(pid) not in (None, PROCESS_NAME)]


def ready_worker(server: Server) -> int:
    """The server's one parse worker, once it has served an ordinary upload (so it is ready: a
    worker that is still starting takes no task)."""
    stored_after(server)
    (worker,) = wait_for_workers(server, 1)
    return worker


def wait_for_workers(server: Server, count: int, timeout_s: float = 60.0) -> list[int]:
    def enough() -> list[int] | None:
        workers = parse_workers(server)
        return workers if len(workers) >= count else None
    return wait_until(enough, loaded_limit(timeout_s), f"{count} parse workers", interval_s=0.1,
                      describe=lambda: start_state(server))


def stored_after(server: Server) -> None:
    """An ordinary upload right after: a fresh worker stores it."""
    measured = measure(server, post_json(json.dumps(SMALL_MAP).encode()))
    assert measured.response.status_code in (200, 201), measured.response.text


def limited(tmp_path_factory, name: str, **env: str):
    """A server of one parse worker and the limits ``env``, for the block; no compute worker
    processes and no planner kernels loaded at its start (``TERREX_WARM_UP=0``): the uploads here
    never reach a compute worker nor plan, and each costs its start (three servers)."""
    return serving(tmp_path_factory.mktemp(name) / "data", env={"TERREX_PARSE_PROCESSES": "1", **env},
                   compute_workers=False, warm_up=False)


@pytest.fixture(scope="module")
def tight(tmp_path_factory):
    """One parse worker of 1 s of CPU time per upload (and 60 s of wall-clock time: CPU time
    comes slowly on a loaded machine), and a cell budget that lets a JSON map hold 10 M values."""
    with limited(tmp_path_factory, "tight", TERREX_PARSE_CPU_S="1", TERREX_PARSE_TIMEOUT_S="60",
                 TERREX_MAX_CELLS="40000000") as server:
        yield server


@pytest.fixture(scope="module")
def stalling(tmp_path_factory):
    """One parse worker of 2 s of wall-clock time per upload."""
    with limited(tmp_path_factory, "stalling", TERREX_PARSE_TIMEOUT_S="2") as server:
        yield server


@pytest.fixture(scope="module")
def small(tmp_path_factory):
    """One parse worker of 64 MiB of address space per upload."""
    with limited(tmp_path_factory, "small", TERREX_PARSE_MEMORY_MIB="64") as server:
        yield server


def in_flight(server: Server) -> float:
    with server.client() as client:
        line = next(line for line in client.get("/metrics").text.splitlines()
                    if line.startswith('terrex_work_in_flight{pool="parse"}'))
    return float(line.split()[-1])


def test_past_the_cpu_limit_the_upload_is_a_413_and_the_worker_is_replaced(tight):
    # legal (9 M values) but ~2.5 s of CPU time to parse: past what a limit of 1 s allows, 1 to
    # 2 s (RLIMIT_CPU counts whole seconds; 4 M values took 1.1 s and were sometimes stored)
    body = nested_rows(3000)
    measured = measure(tight, post_json(body))
    problem = assert_refused(measured, 413, "the JSON map", "CPU time", "TERREX_PARSE_CPU_S", max_seconds=60)
    assert problem["type"] == "urn:terrex:problem:over-budget"
    stored_after(tight)


def test_a_stalled_worker_is_killed_at_the_deadline(stalling):
    worker = ready_worker(stalling)
    os.kill(worker, signal.SIGSTOP)  # it takes the next upload and never answers
    try:
        measured = measure(stalling, post_json(json.dumps(SMALL_MAP).encode()))
    finally:
        if os.path.exists(f"/proc/{worker}"):
            os.kill(worker, signal.SIGKILL)
    assert_refused(measured, 413, "the JSON map", "longer than a parse may take (2 s", max_seconds=5)
    assert measured.seconds >= 2.0
    stored_after(stalling)


def test_a_worker_that_dies_under_an_upload_is_a_422(stalling):
    worker = ready_worker(stalling)
    os.kill(worker, signal.SIGSTOP)  # it takes the next upload, then dies as a crashing reader would
    with ThreadPoolExecutor(1) as pool:
        answer = pool.submit(measure, stalling, post_json(json.dumps(SMALL_MAP).encode()))
        wait_until(lambda: in_flight(stalling) >= 1, loaded_limit(30), "the upload in flight", interval_s=0.02)
        os.kill(worker, signal.SIGKILL)
        measured = answer.result(60)
    assert_refused(measured, 422, "the JSON map", "the reader crashed on it", "SIGKILL")
    stored_after(stalling)


def test_a_worker_that_died_idle_is_replaced_unnoticed(stalling):
    worker = ready_worker(stalling)
    os.kill(worker, signal.SIGKILL)
    # dead, not dying: a process killed while an upload is handed to it takes that upload with it
    # (the kernel's teardown of a worker with torch's pages mapped, from the forkserver, takes a while)
    wait_until(lambda: not alive(worker), loaded_limit(10), "the killed worker's end", interval_s=0.02)
    stored_after(stalling)


def test_past_the_memory_limit_the_upload_is_a_413(small):
    side = 1024
    layers = {name: {"dtype": "float64", "shape": [side, side],
                     "base64": base64.b64encode(np.zeros((side, side)).tobytes()).decode()}
              for name in ("elevation", "a", "b")}  # 3 x 8 MiB as float64, decoded and copied
    body = json.dumps({"resolution": 0.1, "layers": layers}).encode()
    measured = measure(small, post_json(body))
    assert_refused(measured, 413, "the JSON map", "more memory than a parse may take", "TERREX_PARSE_MEMORY_MIB",
                   max_seconds=10)  # (44 MB to send and parse: the limit is met on the way)
    assert measured.server_mb < 100, measured.line()  # the body streams to a file: not held by the server
    stored_after(small)
