"""The service benches' HTTP clients: closed-loop load from client processes (their own CPU
measured), plans one at a time, and what each client library adds to a request."""

from __future__ import annotations

import http.client
import time
from collections.abc import Callable
from typing import NamedTuple

import httpx

from live_server import post_json
from service_workload import percentile


def client_process(base: str, map_id: str, pairs: list, index: int, clients: int, stop_at: float, out,
                   lean: bool = False) -> None:
    """One client: its own process and connection (like a separate robot or user), posting
    plans until ``stop_at`` (time.time()); sends its latencies (ms), error count and the CPU
    seconds it spent posting them (``time.process_time``: its share of the machine). ``lean``:
    through ``http.client`` (keep-alive) instead of httpx, which spends ~0.5 ms more of the
    machine's CPU on each request."""
    latencies, errors, k = [], 0, index
    post = lean_poster(base) if lean else httpx_poster(base)
    began_cpu = time.process_time()
    while time.time() < stop_at:
        start, goal = pairs[k % len(pairs)]
        k += clients
        began = time.perf_counter()
        ok = post({"map_id": map_id, "robot": "scarab2", "start": start, "goal": goal})
        latencies.append((time.perf_counter() - began) * 1000)
        errors += not ok
    out.put((latencies, errors, time.process_time() - began_cpu))


def httpx_poster(base: str) -> Callable[[dict], bool]:
    """``post(body)``: whether ``POST /v1/plans`` answered 200, through an httpx client."""
    client = httpx.Client(base_url=base, timeout=30)

    def post(body: dict) -> bool:
        try:
            return client.post("/v1/plans", json=body).status_code == 200
        except httpx.HTTPError:
            return False

    return post


def lean_poster(base: str) -> Callable[[dict], bool]:
    """:func:`httpx_poster` through ``http.client`` (a new connection after a transport error)."""
    host, _, port = base.removeprefix("http://").partition(":")
    connection = http.client.HTTPConnection(host, int(port), timeout=30)

    def post(body: dict) -> bool:
        nonlocal connection
        try:
            return post_json(connection, "/v1/plans", body)[0] == 200
        except (OSError, http.client.HTTPException):
            connection.close()
            connection = http.client.HTTPConnection(host, int(port), timeout=30)
            return False

    return post


class LoadRun(NamedTuple):
    """A :func:`load_run`'s latencies (ms), errors, and its clients' CPU (s, all together)."""

    latencies: list[float]
    errors: int
    client_cpu_s: float


def load_run(base: str, map_id: str, pairs: list, clients: int, seconds: float, lean: bool = False) -> LoadRun:
    """``clients`` client processes posting plans for ``seconds``; ``lean``: :func:`client_process`'s.
    Processes, not threads: client threads in one interpreter would queue for its GIL and
    add that wait to the latencies they measure."""
    import multiprocessing

    context = multiprocessing.get_context("spawn")
    out = context.Queue()
    stop_at = time.time() + 3.0 + seconds  # spawn start-up before the clock runs
    procs = [context.Process(target=client_process, args=(base, map_id, pairs, i, clients, stop_at, out, lean))
             for i in range(clients)]
    for proc in procs:
        proc.start()
    results = [out.get() for _ in procs]
    for proc in procs:
        proc.join()
    return LoadRun([ms for latencies, _, _ in results for ms in latencies], sum(errors for _, errors, _ in results),
                   sum(cpu for _, _, cpu in results))


def one_at_a_time(post: Callable[[dict], object], bodies: list[dict]) -> list[float]:
    """The latency, ms, of ``post(body)`` for each of ``bodies``, one at a time."""
    latencies = []
    for body in bodies:
        began = time.perf_counter()
        post(body)
        latencies.append((time.perf_counter() - began) * 1000)
    return latencies


def client_cost(client: httpx.Client, connection: http.client.HTTPConnection, n: int = 200) -> dict:
    """p50 latency of ``GET /v2/health/live`` (no work behind it) through ``client`` (httpx) and
    through ``connection`` (``http.client``), alternating: what each client adds to a request."""
    times: dict[str, list[float]] = {"httpx": [], "lean": []}
    for _ in range(n):
        began = time.perf_counter()
        client.get("/v2/health/live")
        times["httpx"].append((time.perf_counter() - began) * 1000)
        began = time.perf_counter()
        connection.request("GET", "/v2/health/live")
        connection.getresponse().read()
        times["lean"].append((time.perf_counter() - began) * 1000)
    return {f"live_{name}_client_p50_ms": round(percentile(values, 50), 3) for name, values in times.items()}
