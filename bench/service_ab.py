"""Two or more services side by side: the same scenarios against each, alternating, in one run.

    python bench/service_ab.py --variant main:/work/main --variant branch:. --rounds 2

A variant is ``NAME:REPO[:KEY=VALUE,...]``: ``terrex serve`` of the checkout ``REPO`` (its own
``.venv/bin/python`` when it has one) with those environment variables. Every service gets the
same model (trained once), maps and costmap (bench/service.py's), then, round after round, each
variant in turn (the order reversed every other round, so that none always goes first):

- ``mixed``: bench/mixed_load.py's 16 clients of mixed reads and writes for ``--mixed-seconds``
  (``--operations``: only those of its operations, e.g. ``costmap_of_a_new_map``),
  with its liveness probe and its bare-asyncio control probe: ``live_p99_ms_under_mixed_load``
  and the control's p99, per variant and round;
- ``spans``: where a plan's time goes (the variants need ``TERREX_SERVER_TIMING=1``): ``--single``
  plans by ``map_id`` + ``robot`` one at a time, then the same while ``--clients`` client processes
  post plans: the medians of each ``Server-Timing`` span, of the latency, and of the latency
  outside the spans (the socket, h11 and uvicorn, the client);
- ``cpu``: the server's CPU per plan (``/proc/PID/task/*/schedstat``, ns), split into the event
  loop's thread (the protocol, the middleware, routing, the route) and the other threads (the
  work pool: the parse, the store's reads, the search, the answer's JSON) and worker processes:
  ``--single`` plans by ``map_id`` + ``robot`` through a lean client, the variants taking turns
  plan by plan, with the search's own time (``stats.seconds``: a wall time, ≈ its CPU on a quiet machine only) and the
  service's own CPU (all of it − the search); then the same split per plan under bench/service.py's
  8-client load for ``--seconds`` (each variant in turn, ``--lean-clients`` as for ``plans``);
- ``plans``: ``--single`` plans by ``map_id`` + ``robot``, one at a time through a lean client
  (``http.client``, keep-alive), the variants taking turns plan by plan (the same pair to each):
  latency p50 / p99, the search's p50 and the service's own time (latency − the answer's
  ``stats.seconds``, the search), then bench/service.py's 8-client load
  for ``--seconds``: plan p50 / p99 (``--lean-clients``: its clients on ``http.client``).

Prints ONE JSON line: per variant, the figures of each round and their medians.
"""

from __future__ import annotations

import argparse
import http.client
import json
import statistics
import sys
import tempfile
import time
from pathlib import Path

import httpx

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from live_server import Server, cpu_per_plan, post_json, server_cpu_ns, upload_model  # noqa: E402 - after the sys.path line above
from mixed_load import OPERATIONS, mixed_load  # noqa: E402 - after the sys.path line above
from service_clients import load_run  # noqa: E402 - after the sys.path line above
from service_workload import LOAD_PAIRS, percentile, queries, synthetic_map, train_model  # noqa: E402 - after the sys.path line above


WARM_PLANS = 20  # cpu: plans to each service before the measured ones
# A plan's answer may take this long: a fresh server's first plans load the compiled planner,
# which on a loaded machine took over a minute at the work threads' lower priority
PLAN_TIMEOUT_S = 600


def parse_variant(text: str) -> tuple[str, Path, dict[str, str]]:
    name, _, rest = text.partition(":")
    repo, _, env_text = rest.partition(":")
    env = dict(item.split("=", 1) for item in env_text.split(",") if item)
    return name, Path(repo or ".").resolve(), env


def set_up(server: Server, model_dir: Path) -> dict:
    """The model as scarab2's default, bench/service.py's maps 0 and 3, map 3's costmap."""
    # a deadline, not a wait: the upload's parse worker runs at nice +5, which a crowded machine can starve for minutes
    with httpx.Client(base_url=server.base, timeout=600) as client:
        assert upload_model(client, "scarab2", model_dir).status_code == 201
        client.put("/v1/models/scarab2/aliases/default", json={"version": 1}).raise_for_status()
        map_id = client.post("/v1/maps", json=synthetic_map(3)).json()["id"]
        costmap = client.post("/v1/costmaps", json={"map_id": map_id, "robot": "scarab2"})
        costmap.raise_for_status()
        return {"map": map_id, "costmap": costmap.json()["id"]}


def single_plans(servers: dict, ids: dict, pairs: list, n: int) -> dict:
    """``n`` plans one at a time, the variants taking turns on each pair."""
    latency: dict[str, list[float]] = {name: [] for name in servers}
    own: dict[str, list[float]] = {name: [] for name in servers}
    search: dict[str, list[float]] = {name: [] for name in servers}
    clients = {name: http.client.HTTPConnection("127.0.0.1", server.port, timeout=PLAN_TIMEOUT_S)
               for name, server in servers.items()}
    try:
        for k, (start, goal) in enumerate(pairs[:n]):
            names = list(servers) if k % 2 == 0 else list(reversed(servers))
            for name in names:
                began = time.perf_counter()
                status, body = post_json(clients[name], "/v1/plans", {"map_id": ids[name]["map"], "robot": "scarab2",
                                                                      "start": start, "goal": goal})
                ms = (time.perf_counter() - began) * 1000
                assert status == 200, body[:300]
                latency[name].append(ms)
                search[name].append(1000 * json.loads(body)["stats"]["seconds"])
                own[name].append(ms - search[name][-1])
    finally:
        for client in clients.values():
            client.close()
    return {name: {"plan_p50_ms": round(percentile(latency[name], 50), 2),
                   "plan_p99_ms": round(percentile(latency[name], 99), 2),
                   "service_own_p50_ms": round(percentile(own[name], 50), 2),
                   "search_p50_ms": round(percentile(search[name], 50), 2)} for name in servers}


def single_cpu(servers: dict, ids: dict, pairs: list, n: int) -> dict:
    """``n`` plans one at a time, the variants taking turns on each pair: each server's CPU per
    plan (:func:`cpu_per_plan`), the search's (``stats.seconds``) and the rest, the service's own."""
    search_us = {name: 0.0 for name in servers}
    clients = {name: http.client.HTTPConnection("127.0.0.1", server.port, timeout=PLAN_TIMEOUT_S)
               for name, server in servers.items()}
    for name in servers:  # a served plan's state, not the first plans' (the costmap's grid prepared, the code loaded)
        for start, goal in pairs[-WARM_PLANS:]:
            post_json(clients[name], "/v1/plans", {"map_id": ids[name]["map"], "robot": "scarab2", "start": start,
                                                   "goal": goal})
    before = {name: server_cpu_ns(server) for name, server in servers.items()}
    try:
        for k, (start, goal) in enumerate(pairs[:n]):
            for name in list(servers) if k % 2 == 0 else list(reversed(servers)):
                status, body = post_json(clients[name], "/v1/plans", {"map_id": ids[name]["map"], "robot": "scarab2",
                                                                      "start": start, "goal": goal})
                assert status == 200, body[:300]
                search_us[name] += 1e6 * json.loads(body)["stats"]["seconds"]
    finally:
        for client in clients.values():
            client.close()
    figures = {}
    for name, server in servers.items():
        per_plan = cpu_per_plan(before[name], server_cpu_ns(server), n)
        figures[name] = {f"single_{key}": round(value, 1) for key, value in per_plan.items()}
        figures[name]["single_search_us"] = round(search_us[name] / n, 1)
        figures[name]["single_own_cpu_us"] = round(per_plan["server_cpu_us"] - search_us[name] / n, 1)
    return figures


def plan_spans(server: Server, map_id: str, pairs: list) -> dict:
    """Median ``Server-Timing`` spans (ms) of plans one at a time, and the client's latency."""
    spans: dict[str, list[float]] = {}
    latency = []
    with httpx.Client(base_url=server.base, timeout=PLAN_TIMEOUT_S) as client:
        for start, goal in pairs:
            began = time.perf_counter()
            answer = client.post("/v1/plans", json={"map_id": map_id, "robot": "scarab2", "start": start, "goal": goal})
            latency.append((time.perf_counter() - began) * 1000)
            answer.raise_for_status()
            for item in answer.headers["server-timing"].split(","):
                name, _, ms = item.strip().partition(";dur=")
                spans.setdefault(name, []).append(float(ms))
            spans.setdefault("search", []).append(1000 * answer.json()["stats"]["seconds"])
    figures = {f"{name}_ms": round(percentile(values, 50), 3) for name, values in spans.items()}
    outside = [total - sum(values[k] for name, values in spans.items() if name != "search")
               for k, total in enumerate(latency)]
    return {**figures, "latency_ms": round(percentile(latency, 50), 3),
            "outside_spans_ms": round(percentile(outside, 50), 3)}


def spans_under_load(server: Server, map_id: str, pairs: list, clients: int, seconds: float) -> dict:
    """:func:`plan_spans` of one more client while ``clients`` client processes post plans."""
    import threading

    load = threading.Thread(target=load_run, args=(server.base, map_id, pairs[1000:8000], clients, seconds))
    load.start()
    time.sleep(5.0)  # the client processes have started (load_run's clock starts 3 s after its spawn)
    figures: dict = {}
    deadline = time.monotonic() + seconds - 3.0
    chunk = 0
    rounds = []
    while time.monotonic() < deadline:
        rounds.append(plan_spans(server, map_id, pairs[chunk:chunk + 10]))
        chunk += 10
    load.join()
    for key in rounds[0]:
        figures[key] = round(statistics.median(r[key] for r in rounds), 3)
    return figures


def medians(rounds: list[dict]) -> dict:
    keys = [key for key, value in rounds[0].items() if isinstance(value, (int, float))]
    return {key: round(statistics.median(r[key] for r in rounds), 2) for key in keys}


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--variant", action="append", required=True, help="NAME:REPO[:KEY=VALUE,...]")
    parser.add_argument("--scenario", choices=("mixed", "plans", "spans", "cpu"), default="mixed")
    parser.add_argument("--rounds", type=int, default=2)
    parser.add_argument("--mixed-clients", type=int, default=16)
    parser.add_argument("--mixed-seconds", type=float, default=30.0)
    parser.add_argument("--operations", default=",".join(OPERATIONS),
                        help="mixed: the operations the clients run, comma-separated (bench/mixed_load.py's)")
    parser.add_argument("--single", type=int, default=200, help="plans one at a time per variant and round")
    parser.add_argument("--clients", type=int, default=8)
    parser.add_argument("--seconds", type=float, default=15.0)
    parser.add_argument("--lean-clients", action="store_true",
                        help="plans: the load's clients on http.client instead of httpx (bench/service.py's lean run)")
    args = parser.parse_args()
    variants = [parse_variant(text) for text in args.variant]

    with tempfile.TemporaryDirectory() as temporary:
        folder = Path(temporary)
        model_dir = train_model(folder / "model")
        servers: dict[str, Server] = {}
        try:
            for name, repo, env in variants:
                python = repo / ".venv" / "bin" / "python"
                servers[name] = Server(folder / f"data-{name}", env=env, repo=repo,
                                       python=str(python) if python.exists() else sys.executable).start()
            if args.scenario == "cpu":
                from protocol_cpu import wait_warm

                for server in servers.values():  # the start-up's work (pools, forkserver preload) is behind them
                    wait_warm(server)
            ids = {name: set_up(server, model_dir) for name, server in servers.items()}
            pairs = queries(LOAD_PAIRS, seed=1)
            results: dict[str, list[dict]] = {name: [] for name in servers}
            for round_ in range(args.rounds):
                order = list(servers) if round_ % 2 == 0 else list(reversed(servers))
                if args.scenario == "plans":
                    single = single_plans(servers, ids, pairs[round_ * args.single:], args.single)
                elif args.scenario == "cpu":
                    single = single_cpu(servers, ids, pairs[round_ * args.single:], args.single)
                for name in order:
                    if args.scenario == "spans":
                        figures = {**{f"one_client_{k}": v for k, v in plan_spans(
                                       servers[name], ids[name]["map"], pairs[2000 + 1000 * round_:][:args.single]).items()},
                                   **{f"under_load_{k}": v for k, v in spans_under_load(
                                       servers[name], ids[name]["map"], pairs[8000 + 2000 * round_:], args.clients,
                                       args.seconds).items()}}
                    elif args.scenario == "mixed":
                        figures = mixed_load(servers[name], ids[name], pairs, args.mixed_clients, args.mixed_seconds,
                                             tuple(args.operations.split(",")))
                        figures = {key: value for key, value in figures.items() if key != "mixed_ms"}
                    elif args.scenario == "cpu":
                        before = server_cpu_ns(servers[name])
                        latencies, errors, _ = load_run(servers[name].base, ids[name]["map"],
                                                     pairs[4000 + 5000 * round_:], args.clients, args.seconds,
                                                     lean=args.lean_clients)
                        loaded = cpu_per_plan(before, server_cpu_ns(servers[name]), max(1, len(latencies)))
                        figures = {**single[name], **{f"load_{key}": round(value, 1) for key, value in loaded.items()},
                                   "load_plan_p50_ms": round(percentile(latencies, 50), 2),
                                   "load_plan_p99_ms": round(percentile(latencies, 99), 2),
                                   "load_requests": len(latencies), "load_errors": errors}
                    else:
                        latencies, errors, _ = load_run(servers[name].base, ids[name]["map"],
                                                     pairs[4000 + 5000 * round_:], args.clients, args.seconds,
                                                     lean=args.lean_clients)
                        figures = {**single[name], "load_plan_p50_ms": round(percentile(latencies, 50), 2),
                                   "load_plan_p99_ms": round(percentile(latencies, 99), 2),
                                   "load_requests": len(latencies), "load_errors": errors}
                    results[name].append(figures)
        finally:
            for server in servers.values():
                server.stop()
    print(json.dumps({"scenario": args.scenario, "variants": {name: {"rounds": rounds, "median": medians(rounds)}
                                                              for name, rounds in results.items()}}))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
