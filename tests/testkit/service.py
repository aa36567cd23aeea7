"""A real Terrex service for the service tests: ``terrex serve`` in a child process on a free
loopback port over a temporary data folder (``bench.live_server``, which the benchmarks use
too), driven over HTTP with httpx, and the checks of its answers the service tests share."""

from __future__ import annotations

import copy
import ctypes
import io
import json
import os
import signal
import time
from collections.abc import Callable
from pathlib import Path
import re

import httpx
import numpy as np

# the server process and raw-socket clients, shared with the benchmarks (re-exported)
from bench import live_server
from bench.live_server import (START_TIMEOUT_S, free_port, probe_liveness, raw_post, read_answer,  # noqa: F401 - re-exported
                               upload_model)
from tests.testkit.processes import tree_cpu_seconds
from tests.testkit.timing import loaded_limit

CLIENT_TIMEOUT_S = 60.0  # a hang guard on one answer, on an idle machine
# a file to append one JSON line per server to as it is stopped or killed: the test that started
# it, its start's wall and CPU seconds, its whole process tree's CPU-seconds by then (its compute
# workers and pools included: once it has ended, what its children used is lost to the test
# process's count, which only sees the children it waited for)
SERVER_TIMES = "TERREX_SERVER_TIMES"


class Server(live_server.Server):
    """The benchmarks' live server, scoring in the service's work threads unless
    ``compute_workers`` (the product's compute worker processes, app/service/compute.py), and
    whose clients wait for an answer up to :data:`CLIENT_TIMEOUT_S` scaled by the load per core:
    beside two busy loops a 16-bin robot-frame costmap took over 60 s to answer
    (tests/app/service/test_service_robots.py).

    The compute workers import torch and load the default models as the service starts: the
    server's process tree 30 s after a start used 4.9 CPU-seconds with the product's two against
    2.7 without (forkserver workers; 9-11 against 2.5 before them), for each of the suite's ~40
    servers. Only the modules that test those processes, or the
    memory and liveness bounds that depend on scoring outside the service's process, need them
    (docs/testing.md).

    The product runs its work threads and worker processes 5 nice levels below the service
    (``TERREX_WORKER_NICE``), so that its event loop keeps the CPU first while work is in flight:
    a server whose liveness or answer times are measured under load keeps that
    (``product_priorities``; by default where it has the compute workers, and every server of
    ``tests.testkit.measured.serving``). Every other test server runs its work at its own priority:
    beside busy cores a thread 5 levels down gets about a third of a nice-0 process's share, and
    the test waits for it (a warm-up, a costmap, a plan). A value set from outside is kept.

    ``warm_up=False``: the start leaves the planner's kernels and the default models to first use (``TERREX_WARM_UP=0``, docs/api.md): for the modules whose
    tests never plan, ~0.6-0.9 CPU-s less per start (docs/testing.md, round 15). The default
    keeps the product's warm-up, whose kernels a first plan would otherwise load (or, on a fresh
    clone, compile) inside a request."""

    def __init__(self, data_dir: Path, *, compute_workers: bool = False, product_priorities: bool | None = None,
                 warm_up: bool = True, **options) -> None:
        options["preexec_fn"] = ending_with_parent(options.get("preexec_fn"))
        super().__init__(data_dir, **options)
        lean = {}
        if not compute_workers:
            lean["TERREX_COMPUTE_PROCESSES"] = "0"
        if not (compute_workers if product_priorities is None else product_priorities):
            lean["TERREX_WORKER_NICE"] = "0"
        if not warm_up:
            lean["TERREX_WARM_UP"] = "0"
        self.env = {**{variable: os.environ.get(variable, value) for variable, value in lean.items()}, **self.env}

    def start(self) -> "Server":
        began = time.monotonic()
        super().start()
        self._started = {"test": os.environ.get("PYTEST_CURRENT_TEST", "").rsplit(" ", 1)[0],
                         "start_s": round(time.monotonic() - began, 2),
                         "start_cpu": round(tree_cpu_seconds(self.process.pid), 2), "began": time.monotonic()}
        return self

    def stop(self) -> None:
        self._record("stop")
        super().stop()

    def kill(self) -> None:
        self._record("kill")
        super().kill()

    def _record(self, how: str) -> None:
        """With ``TERREX_SERVER_TIMES=FILE``: this server's line (:data:`SERVER_TIMES`), once."""
        path, started = os.environ.get(SERVER_TIMES), getattr(self, "_started", None)
        if not path or started is None or self.process is None or self.process.poll() is not None:
            return
        lifetime = time.monotonic() - started.pop("began")
        line = {**started, "how": how, "cpu": round(tree_cpu_seconds(self.process.pid), 2), "lifetime_s": round(lifetime, 1),
                "workers": self.env.get("TERREX_COMPUTE_PROCESSES", "default"),
                "nice": self.env.get("TERREX_WORKER_NICE", "default"), "seed": self.seed}
        self._started = None
        with open(path, "a") as out:
            out.write(json.dumps(line) + "\n")

    def client(self, token: str | None = None) -> httpx.Client:
        client = super().client(token)
        client.timeout = httpx.Timeout(loaded_limit(CLIENT_TIMEOUT_S))
        return client


def view(server: Server, **attributes) -> Server:
    """A copy of ``server`` (the same process: never stopped through the copy) that carries a
    module's own ``attributes`` (its stored ids): a module fixture of the session's shared server
    sets them there, not on the object every module shares."""
    seen = copy.copy(server)
    for name, value in attributes.items():
        setattr(seen, name, value)
    return seen


def ending_with_parent(then: Callable[[], None] | None = None) -> Callable[[], None]:
    """A ``preexec_fn`` that has the child sent SIGTERM when the thread that started it ends
    (Linux ``prctl(PR_SET_PDEATHSIG)``; elsewhere nothing), then runs ``then``: the servers of a
    test process that was killed (an xdist worker ended by SIGTERM or SIGKILL) stop with it
    instead of living on under init. SIGTERM: the service's own shutdown, which ends its pools."""

    def preexec() -> None:
        try:
            ctypes.CDLL(None).prctl(1, signal.SIGTERM, 0, 0, 0)  # 1: PR_SET_PDEATHSIG
        except (OSError, AttributeError):
            pass
        if then is not None:
            then()

    return preexec


def polled(client: httpx.Client, path: str) -> httpx.Response:
    """``GET path`` for a poll, sent again once if the server closed the keep-alive connection as
    it went out (``RemoteProtocolError``): the service closes a connection that sent no request
    within ``TERREX_HEADER_TIMEOUT_S`` (10 s) of its last answer, and a poll that comes that late
    on a loaded machine (the client or the service's event loop starved: the seed test at load
    35 on 2 cores) races that close. A GET may be sent again (RFC 9110, idempotent methods)."""
    try:
        return client.get(path)
    except httpx.RemoteProtocolError:
        return client.get(path)


def wait_for_job(client: httpx.Client, location: str, timeout_s: float = 300.0,
                 states: tuple[str, ...] = ("succeeded", "failed", "cancelled")) -> dict:
    """Poll a job every 0.1 s (one keep-alive request: ~1 ms of CPU) until it reaches one of
    ``states``; ``timeout_s``, a hang guard on an idle machine, is scaled by the load per core."""
    timeout_s = loaded_limit(timeout_s)
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        job = polled(client, location).json()
        if job["state"] in states:
            return job
        time.sleep(0.1)
    raise AssertionError(f"job {location} did not reach {states} in {timeout_s} s: {job}")


def wait_for_job_to(client: httpx.Client, location: str, reached: Callable[[dict], object], what: str,
                    timeout_s: float = 300.0) -> dict:
    """Poll a job until ``reached(job)`` is truthy (its first epoch, its ``running`` state) and
    return the job: the job's own state, not a guess of how long its worker takes to start. An
    AssertionError with the job at once where it ended without reaching it (a failed worker says
    why), and once ``timeout_s`` (a hang guard on an idle machine, as :func:`wait_for_job`'s)
    scaled by the load per core has passed."""
    timeout_s = loaded_limit(timeout_s)
    deadline = time.monotonic() + timeout_s
    while True:
        job = polled(client, location).json()
        if reached(job):
            return job
        if job["state"] in ("succeeded", "failed", "cancelled"):
            raise AssertionError(f"job {location} ended before {what}: {job}")
        if time.monotonic() > deadline:
            raise AssertionError(f"job {location} did not reach {what} in {timeout_s:g} s: {job}")
        time.sleep(0.1)


def first_epoch(job: dict) -> int | None:
    """The job's last reported epoch (None before its first): :func:`wait_for_job_to`'s usual goal."""
    return (job["progress"] or {}).get("epoch")


def npy(response: httpx.Response) -> np.ndarray:
    """The array of a 200 answer in .npy format."""
    assert response.status_code == 200, response.text
    return np.load(io.BytesIO(response.content), allow_pickle=False)


def map_json(elevation: np.ndarray, resolution: float = 0.075, **layers: np.ndarray) -> dict:
    """Native JSON map body (nested rows, NaN as null)."""
    def rows(values: np.ndarray) -> list:
        return [[None if np.isnan(v) else float(v) for v in row] for row in values]
    return {"resolution": resolution, "origin": [0.0, 0.0], "frame": "map",
            "layers": {"elevation": rows(elevation), **{name: rows(v) for name, v in layers.items()}}}


def add_default_model(client: httpx.Client, robot: str, model_dir: Path) -> None:
    """Upload ``model_dir`` as the next version of model ``robot`` and point ``robot@default`` at it."""
    response = upload_model(client, robot, model_dir)
    assert response.status_code == 201, response.text
    alias = client.put(f"/v1/models/{robot}/aliases/default", json={"version": response.json()["version"]})
    assert alias.status_code == 200, alias.text


def upload_runs(client: httpx.Client, paths: list[Path]) -> list[str]:
    files = [("file", (path.name, path.read_bytes(), "application/x-hdf5")) for path in paths]
    response = client.post("/v1/datasets", files=files)
    assert response.status_code in (200, 201), response.text
    return [d["id"] for d in response.json()["datasets"]]


def sse_events(client: httpx.Client, path: str, timeout_s: float = 300.0) -> list[tuple[str, dict]]:
    """All server-sent events of a stream until it ends: (event, data) pairs."""
    events, event, data = [], None, []
    with client.stream("GET", path, timeout=timeout_s) as response:
        assert response.status_code == 200
        assert response.headers["content-type"].startswith("text/event-stream")
        for line in response.iter_lines():
            if line.startswith("event:"):
                event = line.split(":", 1)[1].strip()
            elif line.startswith("data:"):
                data.append(line.split(":", 1)[1].strip())
            elif line == "" and event:
                events.append((event, json.loads("\n".join(data))))
                event, data = None, []
    return events


PROBLEM = "application/problem+json"


def assert_problem(response, status: int, slug: str | None = "any") -> dict:
    """An RFC 9457 problem of ``status``; ``slug`` None means type about:blank."""
    assert response.status_code == status, response.text
    assert response.headers["content-type"].startswith(PROBLEM)
    body = response.json()
    assert body["status"] == status and body["title"]
    if slug != "any":
        assert body["type"] == (f"urn:terrex:problem:{slug}" if slug else "about:blank")
    return body


def refused(response: httpx.Response, status: int, slug: str | None = None) -> dict:
    """An RFC 9457 problem of ``status`` that came back in under a second (idle machine; scaled
    by the load per core, :func:`tests.testkit.timing.loaded_limit`)."""
    assert response.status_code == status, response.text[:500]
    assert response.headers["content-type"].startswith(PROBLEM)
    assert response.elapsed.total_seconds() < loaded_limit(1.0), response.elapsed
    body = response.json()
    assert body["status"] == status and body["title"]
    if slug:
        assert body["type"] == f"urn:terrex:problem:{slug}", body
    return body


def rss_mb(server: Server) -> float:
    """Resident memory of the server process (MB), from /proc."""
    status = open(f"/proc/{server.process.pid}/status").read()
    return int(re.search(r"VmRSS:\s+(\d+) kB", status).group(1)) / 1024
