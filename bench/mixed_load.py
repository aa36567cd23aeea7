"""Liveness while many clients mix reads and writes (``bench/service.py``'s
``live_p99_ms_under_mixed_load``).

``clients`` client processes (16, at ``nice`` 19: :data:`CLIENT_NICE`), each with its own
keep-alive connection, run the operations
of :data:`OPERATIONS` in turn (each starting at its own place) for ``seconds`` from the moment
all are ready: reads of lists,
a map, a map layer and a costmap as ``.npy``, plans on a cached costmap; writes of new maps
(JSON), run files and costmaps of new maps. ``GET /v2/health/live`` is probed every 20 ms from a
process of its own meanwhile (``live_server.probe_liveness``), and for 5 s before, idle, as the
baseline; a second probe meanwhile asks a bare asyncio server that does nothing else
(``control_live_*``): the floor the machine's scheduler sets for any probe at that moment. Reported: the probe's p50/p99/max, each operation's p50/p99, the answers by class
(5xx counted apart) and transport errors.
"""

from __future__ import annotations

import multiprocessing
import random
import time
from collections import Counter

import httpx
import numpy as np

RUN_POSES = 200  # a run file of ~25 KB
# The clients stand for remote robots and users: on this 2-core machine they run at the lowest
# CPU priority, so that what is measured is the service, not its share of the CPU against 16
# load generators (the liveness probe keeps the normal priority, as an orchestrator's would).
CLIENT_NICE = 19


def _new_map(rng: random.Random, side: int = 64) -> dict:
    """A map of its own (elevation and colour, as the bench's scarab2 model reads) as nested JSON."""
    values = np.random.default_rng(rng.randrange(1 << 30)).random((3, side, side)).round(3)
    return {"resolution": 0.075, "origin": [0.0, 0.0],
            "layers": {name: layer.tolist() for name, layer in zip(("elevation", "a", "b"), values)}}


def run_files(count: int, seed: int = 0) -> list[bytes]:
    """``count`` distinct scarab2 run files (their own content, hence their own dataset ids),
    made before the clock runs: the client processes then import no more than httpx."""
    import tempfile
    from pathlib import Path

    from costmodel import Run, TerrainMap, Trajectory, write_run

    files = []
    t = np.arange(RUN_POSES) * 0.1
    zeros = np.zeros(RUN_POSES)
    with tempfile.TemporaryDirectory() as folder:
        for k in range(count):
            values = np.random.default_rng(seed + k)
            layers = {"elevation": values.random((32, 32)), "a": np.zeros((32, 32)), "b": np.zeros((32, 32))}
            run = Run("scarab2", "bench", f"bench:{seed + k}", TerrainMap(layers, 0.075),
                      Trajectory(t=t, x=0.3 + 0.01 * t, y=zeros + 1.0, z=zeros, roll=zeros, pitch=zeros, yaw=zeros,
                                 v_cmd=zeros + 0.3), {"velocity": 1.0 + values.random(RUN_POSES)})
            files.append(write_run(Path(folder) / f"run-{k}.h5", run).read_bytes())
    return files


def _operations(client: httpx.Client, rng: random.Random, ids: dict, pairs: list, runs: list[bytes]) -> dict:
    """Each operation of the mix: name → a call returning the answer's status."""
    def plan() -> int:
        start, goal = pairs[rng.randrange(len(pairs))]
        return client.post("/v1/plans", json={"costmap_id": ids["costmap"], "start": start, "goal": goal}).status_code

    def costmap_of_a_new_map() -> int:
        made = client.post("/v1/maps", json=_new_map(rng, 48))
        if made.status_code not in (200, 201):
            return made.status_code
        return client.post("/v1/costmaps", json={"map_id": made.json()["id"], "robot": "scarab2"}).status_code

    return {
        "list_maps": lambda: client.get("/v1/maps").status_code,
        "get_map": lambda: client.get(f"/v1/maps/{ids['map']}").status_code,
        "map_layer_npy": lambda: client.get(f"/v1/maps/{ids['map']}/layers/elevation").status_code,
        "costmap_npy": lambda: client.get(f"/v1/costmaps/{ids['costmap']}?format=npy").status_code,
        "plan": plan,
        "post_map": lambda: client.post("/v1/maps", json=_new_map(rng)).status_code,
        "post_dataset": lambda: client.post("/v1/datasets", content=runs.pop() if runs else b"",
                                            headers={"Content-Type": "application/x-hdf5"}).status_code,
        "costmap_of_a_new_map": costmap_of_a_new_map,
    }


OPERATIONS = ("list_maps", "get_map", "map_layer_npy", "costmap_npy", "plan", "post_map", "post_dataset",
              "costmap_of_a_new_map")


def _client(base: str, ids: dict, pairs: list, runs: list[bytes], index: int, start, seconds: float, out,
            names: tuple[str, ...] = OPERATIONS) -> None:
    """One client process: the operations ``names`` in turn from ``index`` on, from when every
    client is ready (``start``, a barrier) for ``seconds``."""
    import os

    os.nice(CLIENT_NICE)
    rng = random.Random(index)
    latencies: dict[str, list[float]] = {name: [] for name in names}
    statuses: Counter = Counter()
    errors = 0
    with httpx.Client(base_url=base, timeout=60) as client:
        operations = _operations(client, rng, ids, pairs, runs)
        k = index
        start.wait()
        stop_at = time.monotonic() + seconds
        while time.monotonic() < stop_at:
            name = names[k % len(names)]
            k += 1
            began = time.perf_counter()
            try:
                statuses[operations[name]() // 100] += 1
            except httpx.HTTPError:
                errors += 1
                continue
            latencies[name].append((time.perf_counter() - began) * 1000)
    out.put((latencies, dict(statuses), errors))


def _percentile(values: list[float], q: float) -> float:
    return round(float(np.percentile(values, q)), 2) if values else float("nan")


def control_server(port: int, ready) -> None:
    """The floor of any liveness probe on this machine: a bare asyncio HTTP server in a process
    of its own (the service's priority, nothing else to do) that answers every request at once."""
    import asyncio

    answer = b"HTTP/1.1 200 OK\r\nContent-Type: application/json\r\nContent-Length: 17\r\n\r\n" + b'{"status":"live"}'

    async def handle(reader: asyncio.StreamReader, writer: asyncio.StreamWriter) -> None:
        try:
            while await reader.readuntil(b"\r\n\r\n"):
                writer.write(answer)
                await writer.drain()
        except (asyncio.IncompleteReadError, ConnectionError):  # the probe closed its connection
            writer.close()

    async def main() -> None:
        server = await asyncio.start_server(handle, "127.0.0.1", port)
        ready.set()
        await server.serve_forever()

    asyncio.run(main())


def mixed_load(server, ids: dict, pairs: list, clients: int, seconds: float,
               names: tuple[str, ...] = OPERATIONS) -> dict:
    """Liveness before and during ``clients`` clients of mixed reads and writes (module
    docstring); ``names``: the operations of :data:`OPERATIONS` the clients run (all)."""
    from live_server import probe_liveness

    context = multiprocessing.get_context("spawn")
    idle_out = context.Queue()
    idle = context.Process(target=probe_liveness, args=(server.port, 5.0, idle_out))
    idle.start()
    idle_latencies = idle_out.get()
    idle.join()
    out, live_out = context.Queue(), context.Queue()
    start = context.Barrier(clients + 1)  # every client imported and connected, then the clock runs
    runs = run_files(clients * 16)  # (a client posts one every 8 operations: more than it does in 60 s here)
    procs = [context.Process(target=_client, args=(server.base, ids, pairs, runs[i::clients], i, start, seconds, out, names))
             for i in range(clients)]
    for proc in procs:
        proc.start()
    from live_server import free_port

    control_port, control_ready, control_out = free_port(), context.Event(), context.Queue()
    control = context.Process(target=control_server, args=(control_port, control_ready), daemon=True)
    control.start()
    control_ready.wait(60)
    start.wait()
    probe = context.Process(target=probe_liveness, args=(server.port, seconds, live_out))
    control_probe = context.Process(target=probe_liveness, args=(control_port, seconds, control_out))
    probe.start()
    control_probe.start()
    wait_s = seconds + 300  # a client or probe that died puts nothing: an error, not a wait without end
    results = [out.get(timeout=wait_s) for _ in procs]
    live, floor = live_out.get(timeout=wait_s), control_out.get(timeout=wait_s)
    for proc in (*procs, probe, control_probe):
        proc.join()
    control.kill()
    control.join()
    latencies = {name: [ms for result in results for ms in result[0][name]] for name in names}
    statuses = sum((Counter(result[1]) for result in results), Counter())
    return {"live_p50_ms_under_mixed_load": _percentile(live, 50),
            "live_p99_ms_under_mixed_load": _percentile(live, 99),
            "live_max_ms_under_mixed_load": round(max(live), 2), "live_probes_mixed": len(live),
            "live_p99_ms_before_mixed": _percentile(idle_latencies, 99),
            "control_live_p50_ms_under_mixed_load": _percentile(floor, 50),
            "control_live_p99_ms_under_mixed_load": _percentile(floor, 99),
            "mixed_clients": clients, "mixed_seconds": seconds,
            "mixed_requests": sum(len(v) for v in latencies.values()),
            "mixed_answers": {f"{k}xx": v for k, v in sorted(statuses.items())},
            "mixed_5xx": statuses.get(5, 0), "mixed_transport_errors": sum(result[2] for result in results),
            "mixed_ms": {name: {"p50": _percentile(v, 50), "p99": _percentile(v, 99), "n": len(v)}
                         for name, v in latencies.items()}}
