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
  ``plan_mean_ms`` (``plan_lean_mean_ms``): the mean latency. What the load costs: the server's
  CPU per plan (``server_cpu_ms_per_plan``: all its threads and worker processes,
  ``/proc/PID/task/*/schedstat``) and the clients' (``client_cpu_ms_per_plan``: their
  ``time.process_time`` while posting), and what queueing alone explains:
  ``plan_{p50,p99,mean}_ms_if_only_queued``, the latencies of the same closed loop simulated on
  this machine's cores with nothing else running (bench/queueing.py: the work pool's 4 threads
  sharing the cores, each plan's CPU the in-process search's of a pair, ``planner_cpu_mean_ms``
  on average, plus what the load run measured beyond it); the same ``_lean`` keys for the second
  run. A measured latency above them is the rest of the machine's load (or waits that are not
  for a core: the GIL, locks). ``..._if_only_queued_server``: the same with free clients (their
  CPU left out); ``..._if_only_queued_search``: with a free service too (the searches alone on
  the cores: the bound this machine sets on any service); the differences are the clients'
  share and the service's own.
  Baseline, side by side: ``planner_p50_ms`` / ``planner_p99_ms``, the same queries through
  ``planner.plan_world`` in this process, one at a time (the planner's own cost), and
  ``plan_overhead_p50_ms`` = service p50 − planner p50 under no load (``SINGLE`` plans one at a
  time through httpx, ``plan_unloaded_p50_ms``); ``plan_overhead_lean_p50_ms``: the same for
  ``SINGLE`` further plans through a lean client (``http.client``, keep-alive), and
  ``live_httpx_client_p50_ms`` / ``live_lean_client_p50_ms``: ``GET /v2/health/live`` through
  each, alternating (the clients' own share of every latency). Every pair has its own
  goal, so no plan is answered from a cached cost-to-go field. Like for like: every search of
  the bench, the service's and the baselines in this process, runs on one thread
  (``TERREX_PLAN_THREADS=1``, planner/two_threads.py; without it a baseline alone in this
  process on a quiet host takes two threads for a long plan, where the service's plans under
  load never do).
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
import http.client
import json
import os
import statistics
import sys
import tempfile
import time
from pathlib import Path

import httpx
import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from live_server import Server, costmap_values, cpu_per_plan, post_json, server_cpu_ns, upload_model  # noqa: E402 - after the sys.path line above
from mixed_load import mixed_load  # noqa: E402 - after the sys.path line above
from queueing import closed_loop_latencies  # noqa: E402 - after the sys.path line above
from service_clients import client_cost, load_run, one_at_a_time  # noqa: E402 - after the sys.path line above
from service_scenarios import fleet_plans, ompl_load  # noqa: E402 - after the sys.path line above
from service_workload import LOAD_PAIRS, RESOLUTION, SIZE, percentile, queries, synthetic_map, train_model  # noqa: E402 - after the sys.path line above

WORK_THREADS = 4  # the service's default TERREX_WORK_THREADS
SINGLE = 60  # plans one at a time per client (httpx, then the lean one), each its own goal
# Every search of this bench on one thread, the served ones and the in-process baselines
# (planner.two_threads): the overhead keys then compare like for like.
ONE_THREAD = {"TERREX_PLAN_THREADS": "1"}


def measured_load(server: Server, map_id: str, pairs: list, clients: int, seconds: float, lean: bool,
                  suffix: str) -> dict:
    """:func:`service_clients.load_run` with the server's and the clients' CPU per plan: its
    keys ``plan{suffix}_p50_ms`` ... (see the module docstring)."""
    before = server_cpu_ns(server)
    run = load_run(server.base, map_id, pairs, clients, seconds, lean=lean)
    server_ms = cpu_per_plan(before, server_cpu_ns(server), max(1, len(run.latencies)))["server_cpu_us"] / 1000
    client_ms = run.client_cpu_s * 1000 / max(1, len(run.latencies))
    return {f"plan{suffix}_p50_ms": round(percentile(run.latencies, 50), 2),
            f"plan{suffix}_p99_ms": round(percentile(run.latencies, 99), 2),
            f"plan{suffix}_mean_ms": round(float(np.mean(run.latencies)), 2) if run.latencies else float("nan"),
            f"requests{suffix}": len(run.latencies), f"errors{suffix}": run.errors,
            f"server_cpu{suffix}_ms_per_plan": round(server_ms, 3), f"client_cpu{suffix}_ms_per_plan": round(client_ms, 3)}


def only_queued(figures: dict, suffix: str, planner_cpu_ms: list[float], clients: int) -> dict:
    """``plan{suffix}_{p50,p99,mean}_ms_if_only_queued``: :func:`queueing.closed_loop_latencies`
    of ``clients`` on this machine's cores and the work pool's threads, each plan's CPU the
    in-process search's of a pair (``planner_cpu_ms``, in turn) plus what the load run measured
    beyond the searches' mean (the server's CPU per plan and the clients', less that mean); the
    same with the clients' CPU left out (``..._if_only_queued_server``: free clients) and with
    only the searches' (``..._if_only_queued_search``: a free service and free clients, the
    bound the machine's cores set). Their differences split a latency: the clients' share, the
    service's own, the searches' queue, and (the measured one less the first) the rest of the
    machine."""
    search = np.asarray(planner_cpu_ms)
    server_rest = max(0.0, figures[f"server_cpu{suffix}_ms_per_plan"] - float(np.mean(search)))
    client = figures[f"client_cpu{suffix}_ms_per_plan"]
    plans = max(2000, figures[f"requests{suffix}"])
    out = {}
    for name, demands in (("", search + server_rest + client), ("_server", search + server_rest),
                          ("_search", search)):
        latencies = list(closed_loop_latencies(demands, clients, len(os.sched_getaffinity(0)), WORK_THREADS, plans))
        for stat, value in (("p50", percentile(latencies, 50)), ("p99", percentile(latencies, 99)),
                            ("mean", float(np.mean(latencies)))):
            out[f"plan{suffix}_{stat}_ms_if_only_queued{name}"] = round(value, 2)
    return out


def in_process(model_dir: Path, maps: list[dict], costs: np.ndarray,
               pairs: list) -> tuple[list[float], list[float], list[float]]:
    """The baselines in this process: ``CostModel.costmap`` of ``maps`` and ``planner.plan_world``
    of the first 200 ``pairs`` on ``costs``, one at a time (ms each), and each plan's CPU (ms,
    ``time.thread_time``)."""
    from costmodel import load_model
    from costmodel.io.importers import native_map_from_json
    from planner import GridGeometry, plan_world, warm_up

    model = load_model(model_dir)
    costmap_ms = []
    for payload in maps:
        terrain = native_map_from_json(payload)
        began = time.perf_counter()
        model.costmap(terrain)
        costmap_ms.append((time.perf_counter() - began) * 1000)
    warm_up()
    geometry = GridGeometry(RESOLUTION)
    planner_ms, planner_cpu_ms = [], []
    for start, goal in pairs[:200]:
        began, began_cpu = time.perf_counter(), time.thread_time()
        plan_world(costs, geometry, (start["x"], start["y"]), (goal["x"], goal["y"]))
        planner_ms.append((time.perf_counter() - began) * 1000)
        planner_cpu_ms.append((time.thread_time() - began_cpu) * 1000)
    return costmap_ms, planner_ms, planner_cpu_ms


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

    os.environ.update(ONE_THREAD)  # (read at each search: the in-process baselines below)
    env = {**ONE_THREAD, **({"TERREX_LOOP_WATCH_FILE": str(args.loop_watch.resolve())} if args.loop_watch else {})}
    with tempfile.TemporaryDirectory() as folder:
        folder = Path(folder)
        model_dir = train_model(folder / "model")
        server = Server(folder / "data", env=env).start()
        try:
            with httpx.Client(base_url=server.base, timeout=600) as client:  # (a loaded machine: see service_ab.set_up)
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
                costs = costmap_values(client.get(f"/v1/costmaps/{costmap_id}?format=npy").content)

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
            loads = {**measured_load(server, map_ids[-1], pairs, args.clients, args.seconds, False, ""),
                     **measured_load(server, map_ids[-1], pairs[LOAD_PAIRS // 2:], args.clients, args.seconds, True,
                                     "_lean")}
            fleet = fleet_plans(server.base, map_ids[-1], costs)
            under_ompl = ompl_load(server, costmap_id, pairs, args.ompl_plans, args.ompl_seconds)
        finally:
            server.stop()

        costmap_ms, planner_ms, planner_cpu_ms = in_process(model_dir, maps[1:], costs, pairs)
        for suffix in ("", "_lean"):
            loads.update(only_queued(loads, suffix, planner_cpu_ms, args.clients))

    result = {
        **loads, "clients": args.clients, "seconds": args.seconds,
        "plan_rps": round(loads["requests"] / args.seconds, 1),
        "planner_cpu_mean_ms": round(float(np.mean(planner_cpu_ms)), 2),
        "planner_p50_ms": round(percentile(planner_ms, 50), 2), "planner_p99_ms": round(percentile(planner_ms, 99), 2),
        "plan_unloaded_p50_ms": round(percentile(single, 50), 2),
        "plan_overhead_p50_ms": round(percentile(single, 50) - percentile(planner_ms[:SINGLE], 50), 2),
        "plan_unloaded_lean_p50_ms": round(percentile(lean, 50), 2),
        "plan_overhead_lean_p50_ms": round(percentile(lean, 50) - percentile(planner_ms[SINGLE:2 * SINGLE], 50), 2),
        **clients_ms,
        "cold_costmap_ms": round(statistics.median(cold), 1), "cold_costmap_max_ms": round(max(cold), 1),
        "costmap_in_process_ms": round(statistics.median(costmap_ms), 1),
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
