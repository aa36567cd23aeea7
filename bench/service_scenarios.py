"""bench/service.py's scenarios beyond the plan load: fleet plans to one goal, and liveness
while OMPL plans arrive at once."""

from __future__ import annotations

import time

import httpx
import numpy as np

from live_server import Server, probe_liveness, raw_post, read_answer
from service_workload import RESOLUTION, SIZE, percentile

OMPL_WORKERS = 4  # the service's default TERREX_OMPL_PROCESSES
FLEET_STARTS = 50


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
