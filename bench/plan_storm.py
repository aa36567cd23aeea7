"""A plan storm on a real ``terrex serve``: ``--clients`` threads posting grid plans on costmaps of
mixed sizes and kinds at once for ``--seconds``, every answer checked against the planner in
this process; one JSON line.

    python bench/plan_storm.py [--seconds 120] [--clients 8] [--sizes 24,64,130,257,400] [--pool 300]

The maps (smooth random elevation with unknown holes, and a, b layers) are scored by
``builtin:geometric`` for scarab2 (``[H, W]``) and spot (heading bins ``[K, H, W]``); each
costmap is fetched as ``.npy`` (``heading=all``). A pool of ``--pool`` requests is drawn — a
random costmap, start and goal (sometimes the same cell, sometimes several ``starts`` to one
goal), objective, 4/8 moves, corner cutting, ``astar`` or ``dijkstra``, ``unknown_cost`` — and
answered one at a time by ``planner.plan_world`` here (the reference: its cost, or the
``PlanningError`` a 422 stands for). The clients then post requests from the pool at random
(repeats reach the service's cached cost-to-go fields and prepared grids, shared by its work
threads and pooled search states) and compare each answer's status, ``found`` and cost (1e-9
relative) with the reference. Keys: ``requests``, ``mismatches`` (and the first few
described), ``transport_errors``, ``server_alive`` (the process still running and answering
``/v2/health/live`` at the end), ``by_status``, the load.
"""

from __future__ import annotations

import argparse
import base64
import http.client
import json
import math
import sys
import tempfile
import threading
import time
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from live_server import Server, answers_live, costmap_values, post_json  # noqa: E402 - after the sys.path line above
from protocol_cpu import wait_warm  # noqa: E402 - after the sys.path line above

RESOLUTION = 0.075
ROBOTS = ("scarab2", "spot")


def storm_map(size: int, seed: int) -> dict:
    """A ``size``² map: smooth elevation (m) with a few unknown discs, colour layers, base64 JSON."""
    from scipy.ndimage import gaussian_filter

    rng = np.random.default_rng(seed)
    elevation = gaussian_filter(rng.standard_normal((size, size)), 4) * 3.0
    rows, cols = np.ogrid[:size, :size]
    for _ in range(max(1, size // 40)):
        r, c = rng.integers(0, size, 2)
        elevation[(rows - r) ** 2 + (cols - c) ** 2 <= int(rng.integers(1, 1 + max(2, size // 12))) ** 2] = np.nan
    layers = {"elevation": elevation, "a": gaussian_filter(rng.standard_normal((size, size)), 8) * 40.0,
              "b": gaussian_filter(rng.standard_normal((size, size)), 8) * 40.0}
    return {"resolution": RESOLUTION, "origin": [0.0, 0.0], "frame": "map",
            "layers": {name: {"dtype": "float32", "shape": [size, size],
                              "base64": base64.b64encode(values.astype("<f4").tobytes()).decode()}
                       for name, values in layers.items()}}


def costmaps(server: Server, sizes: list[int]) -> list[dict]:
    """Each map's costmap for each robot: its id, values (``[H, W]`` or ``[K, H, W]``) and grid."""
    out = []
    with server.client() as client:
        for index, size in enumerate(sizes):
            answer = client.post("/v1/maps", json=storm_map(size, index))
            answer.raise_for_status()
            map_id = answer.json()["id"]
            for robot in ROBOTS:
                record = client.post("/v1/costmaps", json={"map_id": map_id, "model": "builtin:geometric",
                                                            "robot": robot})
                record.raise_for_status()
                description = record.json()
                values = client.get(f"/v1/costmaps/{description['id']}", params={"format": "npy", "heading": "all"})
                values.raise_for_status()
                array = costmap_values(values.content)
                out.append({"id": description["id"], "values": array[0] if array.shape[0] == 1 else array,
                            "resolution": description["resolution"], "origin": description["origin"],
                            "robot": robot, "size": size})
    return out


def cell_centre(rng: np.random.Generator, record: dict) -> dict:
    """A random cell's centre (m) on a costmap's grid, as a request's point."""
    height, width = record["values"].shape[-2:]
    resolution, (x0, y0) = record["resolution"], record["origin"]
    row, col = int(rng.integers(height)), int(rng.integers(width))
    return {"x": (col + 0.5) * resolution + x0, "y": (row + 0.5) * resolution + y0}


def draw_requests(records: list[dict], count: int, seed: int) -> list[tuple[dict, dict]]:
    """``count`` (request body, reference) pairs; the reference is ``{"status": 200, "found", "costs"}``
    (one cost per start, None where not found) or ``{"status": 422}``."""
    import planner
    from planner import GridGeometry

    rng = np.random.default_rng(seed)
    pairs = []
    for _ in range(count):
        record = records[int(rng.integers(len(records)))]
        geometry = GridGeometry(record["resolution"], record["origin"][0], record["origin"][1])

        goal = cell_centre(rng, record)
        starts = [goal if rng.random() < 0.05 else cell_centre(rng, record)
                  for _ in range(1 if rng.random() < 0.8 else 3)]
        options = {"objective": str(rng.choice(["cell_sum", "cost_distance"])),
                   "connectivity": int(rng.choice([4, 8])), "corner_cutting": bool(rng.random() < 0.6),
                   "method": str(rng.choice(["astar", "astar", "dijkstra"]))}
        if rng.random() < 0.3:
            options["unknown_cost"] = float(rng.uniform(5.0, 30.0))
        body = {"costmap_id": record["id"], "goal": goal, **options}
        body.update({"start": starts[0]} if len(starts) == 1 else {"starts": starts})
        try:
            paths = [planner.plan_world(record["values"], geometry, (s["x"], s["y"]), (goal["x"], goal["y"]),
                                        **options) for s in starts]
            reference = {"status": 200, "costs": [path.cost if path.found else None for path in paths]}
        except planner.PlanningError:
            reference = {"status": 422}
        pairs.append((body, reference))
    return pairs


def mismatch(status: int, payload: bytes, reference: dict) -> str | None:
    """How an answer differs from its reference (None: it does not)."""
    if status != reference["status"]:
        return f"status {status}, expected {reference['status']}: {payload[:200]!r}"
    if status != 200:
        return None
    answer = json.loads(payload)
    plans = answer["plans"] if "plans" in answer else [answer]
    costs = [plan["cost"] if plan["found"] else None for plan in plans]
    for got, expected in zip(costs, reference["costs"], strict=True):
        if (got is None) != (expected is None) or (got is not None and not math.isclose(got, expected, rel_tol=1e-9)):
            return f"costs {costs}, expected {reference['costs']}"
    return None


def storm(server: Server, pairs: list[tuple[dict, dict]], clients: int, seconds: float, seed: int) -> dict:
    """``clients`` threads posting random pairs for ``seconds``; the tallies."""
    lock = threading.Lock()
    tally: dict = {"requests": 0, "mismatches": 0, "transport_errors": 0, "by_status": {}, "examples": []}
    stop_at = time.monotonic() + seconds

    def client(index: int) -> None:
        rng = np.random.default_rng([seed, index])
        connection = http.client.HTTPConnection("127.0.0.1", server.port, timeout=60)
        while time.monotonic() < stop_at:
            body, reference = pairs[int(rng.integers(len(pairs)))]
            try:
                status, payload = post_json(connection, "/v1/plans", body)
            except (OSError, http.client.HTTPException) as error:
                connection.close()
                connection = http.client.HTTPConnection("127.0.0.1", server.port, timeout=60)
                with lock:
                    tally["transport_errors"] += 1
                    if len(tally["examples"]) < 5:
                        tally["examples"].append({"body": body, "problem": repr(error)})
                continue
            problem = mismatch(status, payload, reference)
            with lock:
                tally["requests"] += 1
                tally["by_status"][str(status)] = tally["by_status"].get(str(status), 0) + 1
                if problem is not None:
                    tally["mismatches"] += 1
                    if len(tally["examples"]) < 5:
                        tally["examples"].append({"body": body, "problem": problem})
        connection.close()

    with ThreadPoolExecutor(clients, thread_name_prefix="storm") as pool:
        list(pool.map(client, range(clients)))
    return tally


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--seconds", type=float, default=120.0)
    parser.add_argument("--clients", type=int, default=8)
    parser.add_argument("--sizes", default="24,64,130,257,400")
    parser.add_argument("--pool", type=int, default=300, help="distinct requests drawn")
    parser.add_argument("--seed", type=int, default=0)
    args = parser.parse_args()
    load_before = open("/proc/loadavg").read().split()[:3]
    began = time.perf_counter()
    with tempfile.TemporaryDirectory(prefix="plan_storm_") as folder:
        server = Server(Path(folder) / "data").start()
        try:
            wait_warm(server)  # its kernels loaded and pools up: the storm's plans answer at once
            records = costmaps(server, [int(size) for size in args.sizes.split(",")])
            pairs = draw_requests(records, args.pool, args.seed)
            tally = storm(server, pairs, args.clients, args.seconds, args.seed)
            alive = server.process is not None and server.process.poll() is None and answers_live(server.port)
        finally:
            server.stop()
    print(json.dumps({**tally, "server_alive": alive, "clients": args.clients, "seconds": args.seconds,
                      "costmaps": [{"robot": r["robot"], "shape": list(r["values"].shape)} for r in records],
                      "pool": len(pairs), "pool_422": sum(ref["status"] == 422 for _, ref in pairs),
                      "wall_s": round(time.perf_counter() - began, 1),
                      "loadavg_before_after": [load_before, open("/proc/loadavg").read().split()[:3]]}))


if __name__ == "__main__":
    main()
