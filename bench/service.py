"""Service latency, measured over HTTP against a real ``terrex serve`` process.

    python bench/service.py --json

Prints ONE JSON line:

- ``plan_p50_ms``, ``plan_p99_ms``: ``POST /v1/plans`` on a 512² map whose costmap is cached,
  ``--clients`` (8) concurrent clients for ``--seconds`` (30), random start/goal pairs (fixed
  seed); ``requests`` and ``errors`` (non-200 answers or transport errors) of that run.
  ``plan_lean_p50_ms``, ``plan_lean_p99_ms``, ``requests_lean``, ``errors_lean``: the same load
  run once more on the other half of the pairs (goals the first run did not ask: the same work,
  no cached fields), its clients on ``http.client`` instead of httpx (~0.5 ms less of the 2
  cores' CPU per request: the clients share the machine with the service).
  Baseline, side by side: ``planner_p50_ms`` / ``planner_p99_ms``, the same queries through
  ``planner.plan_world`` in this process, one at a time (the planner's own cost), and
  ``plan_overhead_p50_ms`` = service p50 − planner p50 under no load (``SINGLE`` plans one at a
  time through httpx, ``plan_unloaded_p50_ms``); ``plan_overhead_lean_p50_ms``: the same for
  ``SINGLE`` further plans through a lean client (``http.client``, keep-alive), and
  ``live_httpx_client_p50_ms`` / ``live_lean_client_p50_ms``: ``GET /v2/health/live`` through
  each, alternating (the clients' own share of every latency). Every pair has its own
  goal, so no plan is answered from a cached cost-to-go field.
- ``fleet_*``: ``FLEET_STARTS`` (50) plans to one shared goal, one request each: the service
  (``fleet_service_p50_ms`` over the plans after the first two, ``fleet_cached_answers``:
  answers from a cached field) against A* in this process on the same pairs.
- ``cold_costmap_ms``: ``POST /v1/costmaps`` for a 512² map not scored before (median of 3
  fresh maps; the model is loaded, its costmap is not cached), against
  ``costmap_in_process_ms``, ``CostModel.costmap`` on the same maps in this process.
- ``live_p99_ms_under_ompl_load`` (and p50, max): ``GET /v2/health/live`` every 20 ms over one
  keep-alive connection from a process of its own (as a liveness probe), for
  ``--ompl-seconds`` (20) from the moment ``--ompl-plans`` (45) ``ompl:rrtstar`` plans with
  ``time_limit`` 12 s arrive at once on the cached costmap; baseline, side by side:
  ``live_p99_ms_idle``, the same probe for 5 s before (after 4 short OMPL plans have started
  the pool's worker processes). ``ompl_answers`` counts the plans'
  answers: 200 (planned in the first round: the OMPL pool's processes run that many at once),
  503 (refused at once, pool and queue full), and those still queued when the probe ended
  (their clients then leave, which drops them). The plans' clients are raw sockets connected
  beforehand: a client library in 45 threads of this process would slow the probe's machine.

The model is a scarab2 terrex-cnn-v1 model (w = 8, elevation + a + b; pinned: scarab2's default is
heading-aware, whose 16-bin costmap OMPL does not plan on) trained for one epoch on one
simulated run: scoring and planning speed do not depend on how well it was trained.
- ``live_p99_ms_under_mixed_load`` (and p50, max, ``mixed_ms`` per operation, ``mixed_5xx``):
  liveness while ``--mixed-clients`` (16) client processes mix reads and writes for
  ``--mixed-seconds`` (30): lists, a map, a layer and a costmap as .npy, plans, new maps, run
  files and costmaps (``bench/mixed_load.py``); baseline, side by side:
  ``live_p99_ms_before_mixed``, the same probe idle for 5 s before. ``--only-mixed`` runs that
  scenario alone.

Targets: plan p99 < 250 ms, cold costmap < 1 s (issue 6); plan p99 < 100 ms at 8 clients,
live p99 < 50 ms under 45 OMPL plans (issue 11); live p99 < 50 ms under the mixed load (issue 26).
"""

from __future__ import annotations

import argparse
import base64
import http.client
import json
import statistics
import sys
import tempfile
import time
from collections.abc import Callable
from pathlib import Path

import httpx
import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from live_server import Server, post_json, probe_liveness, raw_post, read_answer, upload_model  # noqa: E402 - after the sys.path line above
from mixed_load import mixed_load  # noqa: E402 - after the sys.path line above

SIZE = 512
RESOLUTION = 0.075
OMPL_WORKERS = 4  # the service's default TERREX_OMPL_PROCESSES
LOAD_PAIRS = 20000  # more than a 30 s load run posts: no goal repeats
FLEET_STARTS = 50
SINGLE = 60  # plans one at a time per client (httpx, then the lean one), each its own goal


def synthetic_map(seed: int) -> dict:
    """A 512² map with smooth elevation (m) and colour (Lab a, b) layers, as base64 JSON."""
    from scipy.ndimage import gaussian_filter

    rng = np.random.default_rng(seed)
    layers = {"elevation": gaussian_filter(rng.standard_normal((SIZE, SIZE)), 6) * 2.0,
              "a": gaussian_filter(rng.standard_normal((SIZE, SIZE)), 10) * 40.0,
              "b": gaussian_filter(rng.standard_normal((SIZE, SIZE)), 10) * 40.0}
    return {"resolution": RESOLUTION, "origin": [0.0, 0.0], "frame": "map",
            "layers": {name: {"dtype": "float32", "shape": [SIZE, SIZE],
                              "base64": base64.b64encode(values.astype("<f4").tobytes()).decode()}
                       for name, values in layers.items()}}


def train_model(folder: Path) -> Path:
    from costmodel import train
    from costmodel.sim import simulate_runs

    runs = simulate_runs("scarab2", 2, 0)
    # the thesis network: its costmap has one bin, as the OMPL and plan figures of earlier runs had
    return train(runs[:1], robot="scarab2", cost="velocity", epochs=1, val_runs=runs[1:],
                 architecture_id="terrex-cnn-v1").save(folder)


def queries(n: int, seed: int) -> list[tuple[dict, dict]]:
    rng = np.random.default_rng(seed)
    span = SIZE * RESOLUTION
    points = rng.uniform(0.05 * span, 0.95 * span, size=(n, 4))
    return [({"x": a, "y": b}, {"x": c, "y": d}) for a, b, c, d in points.tolist()]


def percentile(values: list[float], q: float) -> float:
    return float(np.percentile(np.asarray(values), q)) if values else float("nan")


def client_process(base: str, map_id: str, pairs: list, index: int, clients: int, stop_at: float, out,
                   lean: bool = False) -> None:
    """One client: its own process and connection (like a separate robot or user), posting
    plans until ``stop_at`` (time.time()); sends its latencies (ms) and error count. ``lean``:
    through ``http.client`` (keep-alive) instead of httpx, which spends ~0.5 ms more of the
    machine's CPU on each request."""
    latencies, errors, k = [], 0, index
    post = lean_poster(base) if lean else httpx_poster(base)
    while time.time() < stop_at:
        start, goal = pairs[k % len(pairs)]
        k += clients
        began = time.perf_counter()
        ok = post({"map_id": map_id, "robot": "scarab2", "start": start, "goal": goal})
        latencies.append((time.perf_counter() - began) * 1000)
        errors += not ok
    out.put((latencies, errors))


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


def load_run(base: str, map_id: str, pairs: list, clients: int, seconds: float,
             lean: bool = False) -> tuple[list[float], int]:
    """``clients`` client processes posting plans for ``seconds``; (latencies in ms, errors);
    ``lean``: :func:`client_process`'s.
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
    return [ms for latencies, _ in results for ms in latencies], sum(errors for _, errors in results)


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


def fleet_plans(base: str, map_id: str, costs: np.ndarray) -> dict:
    """Plans of ``FLEET_STARTS`` robots to one shared goal, one request each, one at a time:
    the first searches (A*), the second makes the goal's cost-to-go field, the rest walk it
    (``stats.cached_field``). Baseline, side by side: the same pairs through
    ``planner.plan_world`` (A*) in this process."""
    from planner import GridGeometry, plan_world, warm_up

    rng = np.random.default_rng(7)
    span = SIZE * RESOLUTION
    goal = {"x": 0.5 * span, "y": 0.5 * span}
    starts = [{"x": x, "y": y} for x, y in rng.uniform(0.05 * span, 0.95 * span, size=(FLEET_STARTS, 2)).tolist()]
    service_ms, cached = [], 0
    with httpx.Client(base_url=base, timeout=60) as client:
        for start in starts:
            began = time.perf_counter()
            answer = client.post("/v1/plans", json={"map_id": map_id, "robot": "scarab2", "start": start,
                                                    "goal": goal}).json()
            service_ms.append((time.perf_counter() - began) * 1000)
            cached += bool(answer["stats"]["cached_field"])
    warm_up()
    geometry = GridGeometry(RESOLUTION)
    planner_ms = []
    for start in starts:
        began = time.perf_counter()
        plan_world(costs, geometry, (start["x"], start["y"]), (goal["x"], goal["y"]))
        planner_ms.append((time.perf_counter() - began) * 1000)
    return {"fleet_starts": FLEET_STARTS, "fleet_cached_answers": cached,
            "fleet_service_p50_ms": round(percentile(service_ms[2:], 50), 2),
            "fleet_service_total_ms": round(sum(service_ms), 1),
            "fleet_astar_in_process_p50_ms": round(percentile(planner_ms[2:], 50), 2),
            "fleet_astar_in_process_total_ms": round(sum(planner_ms), 1)}


def live_probe(port: int, seconds: float):
    """Start :func:`probe_liveness` in a process of its own; returns (process, queue)."""
    import multiprocessing

    context = multiprocessing.get_context("spawn")
    out = context.Queue()
    process = context.Process(target=probe_liveness, args=(port, seconds, out))
    process.start()
    return process, out


def ompl_load(server: Server, costmap_id: str, pairs: list, plans: int, seconds: float) -> dict:
    """Liveness while ``plans`` OMPL plans arrive at once (see the module docstring)."""
    # Start the OMPL pool's worker processes first, as in a service that has planned before.
    warm = [raw_post(server, "/v1/plans", {"costmap_id": costmap_id, "start": start, "goal": goal,
                                           "method": "ompl:rrtstar", "time_limit": 0.5})
            for start, goal in pairs[:OMPL_WORKERS]]
    for sock in warm:
        read_answer(sock, 120)
        sock.close()
    idle_probe, idle_out = live_probe(server.port, 5.0)
    idle = idle_out.get()
    idle_probe.join()
    sockets = []
    probe, out = live_probe(server.port, seconds)
    time.sleep(1.0)  # the probe has started
    for start, goal in pairs[:plans]:
        sockets.append(raw_post(server, "/v1/plans", {"costmap_id": costmap_id, "start": start, "goal": goal,
                                                      "method": "ompl:rrtstar", "time_limit": 12.0}))
    began = time.monotonic()
    answers = {"200": 0, "503": 0, "other": 0, "still_queued": 0}
    for sock in sockets:
        try:
            status, _, _, _ = read_answer(sock, max(0.1, seconds - (time.monotonic() - began)))
            answers[str(status) if status in (200, 503) else "other"] += 1
        except OSError:  # (socket.timeout) still waiting for a process when the probe ended
            answers["still_queued"] += 1
    live = out.get()
    probe.join()
    for sock in sockets:
        sock.close()
    return {"live_p50_ms_under_ompl_load": round(percentile(live, 50), 2),
            "live_p99_ms_under_ompl_load": round(percentile(live, 99), 2),
            "live_max_ms_under_ompl_load": round(max(live), 2), "live_probes": len(live),
            "live_p99_ms_idle": round(percentile(idle, 99), 2), "live_p50_ms_idle": round(percentile(idle, 50), 2),
            "ompl_plans": plans, "ompl_seconds": seconds, "ompl_answers": answers}


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--json", action="store_true", help="print one JSON line")
    parser.add_argument("--clients", type=int, default=8)
    parser.add_argument("--seconds", type=float, default=30.0)
    parser.add_argument("--ompl-plans", type=int, default=45)
    parser.add_argument("--ompl-seconds", type=float, default=20.0)
    parser.add_argument("--mixed-clients", type=int, default=16)
    parser.add_argument("--mixed-seconds", type=float, default=30.0)
    parser.add_argument("--only-mixed", action="store_true", help="run the mixed-load scenario alone")
    parser.add_argument("--loop-watch", type=Path, metavar="FILE",
                        help="the server samples what delays its event loop and writes it to FILE at its stop "
                             "(TERREX_LOOP_WATCH_FILE, app/service/loop_watch.py)")
    args = parser.parse_args()

    from costmodel import load_model
    from planner import GridGeometry, plan_world, warm_up

    with tempfile.TemporaryDirectory() as folder:
        folder = Path(folder)
        model_dir = train_model(folder / "model")
        server = Server(folder / "data", env={"TERREX_LOOP_WATCH_FILE": str(args.loop_watch.resolve())}
                        if args.loop_watch else None).start()
        try:
            with httpx.Client(base_url=server.base, timeout=120) as client:
                assert upload_model(client, "scarab2", model_dir).status_code == 201
                client.put("/v1/models/scarab2/aliases/default", json={"version": 1}).raise_for_status()
                maps = [synthetic_map(seed) for seed in range(4)]
                map_ids = [client.post("/v1/maps", json=m).json()["id"] for m in maps]
                client.post("/v1/costmaps", json={"map_id": map_ids[0], "robot": "scarab2"}).raise_for_status()

                cold = []
                for map_id in map_ids[1:]:
                    began = time.perf_counter()
                    response = client.post("/v1/costmaps", json={"map_id": map_id, "robot": "scarab2"})
                    cold.append((time.perf_counter() - began) * 1000)
                    assert response.status_code == 201 and not response.json()["cached"], response.text
                costmap_id = response.json()["id"]
                costs = np.load(__import__("io").BytesIO(client.get(f"/v1/costmaps/{costmap_id}?format=npy").content))

                # every pair its own goal: no plan of the load run is answered from a cached field
                # (the baseline searches each pair; fleet_plans measures the cache)
                pairs = queries(LOAD_PAIRS, seed=1)
                for start, goal in pairs[:5]:  # warm connections and caches
                    client.post("/v1/plans", json={"map_id": map_ids[0], "robot": "scarab2", "start": start, "goal": goal})
                plans = [{"map_id": map_ids[-1], "robot": "scarab2", "start": start, "goal": goal}
                         for start, goal in pairs[:2 * SINGLE]]
                single = one_at_a_time(lambda body: client.post("/v1/plans", json=body), plans[:SINGLE])
                connection = http.client.HTTPConnection("127.0.0.1", server.port, timeout=60)
                lean = one_at_a_time(lambda body: post_json(connection, "/v1/plans", body), plans[SINGLE:])
                clients_ms = client_cost(client, connection)
                connection.close()

            under_mixed = mixed_load(server, {"map": map_ids[-1], "costmap": costmap_id}, pairs, args.mixed_clients,
                                     args.mixed_seconds)
            if args.only_mixed:
                print(json.dumps(under_mixed) if args.json else under_mixed)
                return 0
            latencies, errors = load_run(server.base, map_ids[-1], pairs, args.clients, args.seconds)
            lean_latencies, lean_errors = load_run(server.base, map_ids[-1], pairs[LOAD_PAIRS // 2:], args.clients,
                                                   args.seconds, lean=True)
            fleet = fleet_plans(server.base, map_ids[-1], costs)
            under_ompl = ompl_load(server, costmap_id, pairs, args.ompl_plans, args.ompl_seconds)
        finally:
            server.stop()

        model = load_model(model_dir)
        from costmodel.io.importers import native_map_from_json

        in_process = []
        for payload in maps[1:]:
            terrain = native_map_from_json(payload)
            began = time.perf_counter()
            model.costmap(terrain)
            in_process.append((time.perf_counter() - began) * 1000)
        warm_up()
        geometry = GridGeometry(RESOLUTION)
        planner_ms = []
        for start, goal in pairs[:200]:
            began = time.perf_counter()
            plan_world(costs, geometry, (start["x"], start["y"]), (goal["x"], goal["y"]))
            planner_ms.append((time.perf_counter() - began) * 1000)

    result = {
        "plan_p50_ms": round(percentile(latencies, 50), 2), "plan_p99_ms": round(percentile(latencies, 99), 2),
        "requests": len(latencies), "errors": errors, "clients": args.clients, "seconds": args.seconds,
        "plan_rps": round(len(latencies) / args.seconds, 1),
        "plan_lean_p50_ms": round(percentile(lean_latencies, 50), 2),
        "plan_lean_p99_ms": round(percentile(lean_latencies, 99), 2),
        "requests_lean": len(lean_latencies), "errors_lean": lean_errors,
        "planner_p50_ms": round(percentile(planner_ms, 50), 2), "planner_p99_ms": round(percentile(planner_ms, 99), 2),
        "plan_unloaded_p50_ms": round(percentile(single, 50), 2),
        "plan_overhead_p50_ms": round(percentile(single, 50) - percentile(planner_ms[:SINGLE], 50), 2),
        "plan_unloaded_lean_p50_ms": round(percentile(lean, 50), 2),
        "plan_overhead_lean_p50_ms": round(percentile(lean, 50) - percentile(planner_ms[SINGLE:2 * SINGLE], 50), 2),
        **clients_ms,
        "cold_costmap_ms": round(statistics.median(cold), 1), "cold_costmap_max_ms": round(max(cold), 1),
        "costmap_in_process_ms": round(statistics.median(in_process), 1),
        **fleet, **under_ompl, **under_mixed,
        "map": [SIZE, SIZE], "targets": {  # issue 25's (plan p99 was < 100 before it) and issue 26's
            "plan_p99_ms": 25, "plan_overhead_p50_ms": 1, "cold_costmap_ms": 1000,
            "live_p99_ms_under_ompl_load": 50, "live_p99_ms_under_mixed_load": 50, "ompl_answered_200": 30},
    }
    if args.json:
        print(json.dumps(result))
    else:
        for key, value in result.items():
            print(f"{key:>24}: {value}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
