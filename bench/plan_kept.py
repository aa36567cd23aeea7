"""Plans on a kept grid, with and without landmarks (planner/landmarks.py), interleaved pair by
pair in one process: one JSON line.

    python bench/plan_kept.py [--pairs 300] [--costmap FILE.npy]

- ``service_512``: bench/service.py's workload — the 512² costmap its model scores for its last
  map (bench/service_workload.py: ``synthetic_map(3)``, the one-epoch scarab2 model; or
  ``--costmap``, that costmap saved as .npy) and its pairs (``queries(LOAD_PAIRS, seed=1)``, as
  cells), A* ``cell_sum``, 8-connected. Per pair, CPU ms (``time.thread_time``) of: ``kept`` a
  kept grid as the service keeps it (``planner.planning.prepared`` + ``plan_prepared``, which
  builds landmarks where they pay: ``landmarks_built`` says whether it did), ``no_landmarks``
  the same grid planned without them, and ``forced_landmarks`` the search with a landmark table
  built anyway (what the rule declines). Mean, p50, p99, mean expansions; the one-off build
  (seconds, bytes); and what bench/queueing.py predicts for 8 closed-loop clients on this
  machine's cores and the service's 4 work threads whose plans need only each variant's search
  CPU (``p99_if_only_queued_search_ms``: the bound the cores set, bench/service.py's
  ``..._if_only_queued_search``).
- ``random_1024``: a kept 1024² grid of costs uniform in [1, 10) (``random_costmap(1024,
  seed=7)``: not bench/plan.py's seed 0) and random pairs: ``kept_grid_p99_ms`` without
  landmarks and ``kept_grid_landmarks_p99_ms`` with them (built before the timed plans), their
  means, p50s and expansions, and the build.

bench/plan.py's single-plan figures (against route_through_array and pyastar2d) never use
landmarks: they time one plan per call, as the baselines do.
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))

from queueing import closed_loop_latencies

CLIENTS, WORK_THREADS = 8, 4  # bench/service.py's load: its clients, the service's default work threads


def service_costmap(path: str | None) -> np.ndarray:
    """bench/service.py's cached costmap: ``path`` (a 2-D .npy, its header checked against the
    cell budget before the data are read) if given, else scored here as the bench does."""
    if path:
        from costmodel.core.budget import check_map_cells
        from costmodel.core.errors import TerrexError
        from costmodel.io.npyfile import read_npy

        def check_shape(shape: tuple[int, ...]) -> None:
            if len(shape) != 2:
                raise SystemExit(f"{path}: the costmap must be a 2-D [H, W] array, got shape {shape}")
            check_map_cells(shape[0], shape[1], "costmap")

        try:
            return read_npy(path, check_shape)
        except TerrexError as exc:  # a one-line message, not a traceback
            raise SystemExit(f"{path}: {exc}") from None
    from costmodel import load_model
    from costmodel.io.importers import native_map_from_json
    from service_workload import synthetic_map, train_model

    with tempfile.TemporaryDirectory() as folder:
        model = load_model(train_model(Path(folder) / "model"))
        return np.asarray(model.costmap(native_map_from_json(synthetic_map(3))))


def interleaved(variants: dict, pairs: list) -> dict[str, dict[str, list[float]]]:
    """Each variant's CPU ms and expansions per pair, the variants in turn per pair (the order
    reversed every other pair)."""
    out: dict[str, dict[str, list[float]]] = {name: {"cpu_ms": [], "expanded": []} for name in variants}
    costs = {}
    for index, (start, goal) in enumerate(pairs):
        names = list(variants) if index % 2 == 0 else list(variants)[::-1]
        for name in names:
            began = time.thread_time()
            path = variants[name](start, goal)
            out[name]["cpu_ms"].append((time.thread_time() - began) * 1000)
            out[name]["expanded"].append(path.expanded)
            costs[name] = path.cost
        first = costs[names[0]]
        assert all(abs(cost - first) <= 1e-9 * first for cost in costs.values()), (start, goal, costs)
    return out


def summary(runs: dict[str, list[float]], cores: int) -> dict[str, float]:
    cpu = np.asarray(runs["cpu_ms"])
    queued = closed_loop_latencies(cpu, CLIENTS, cores, WORK_THREADS, 2000)
    return {"mean_ms": round(float(cpu.mean()), 3), "p50_ms": round(float(np.percentile(cpu, 50)), 3),
            "p99_ms": round(float(np.percentile(cpu, 99)), 3), "expanded_mean": round(float(np.mean(runs["expanded"]))),
            "p99_if_only_queued_search_ms": round(float(np.percentile(queued, 99)), 2)}


def cell(values) -> tuple[int, int]:
    """A (row, col) pair as ints."""
    row, col = values
    return int(row), int(col)


def service_case(costmap: np.ndarray, count: int, cores: int) -> dict:
    import planner
    from planner import landmarks
    from planner.methods.grid_search import grid_search
    from planner.objectives import get_objective
    from planner.planning import plan_prepared, prepared
    from service_workload import LOAD_PAIRS, RESOLUTION, queries

    geometry = planner.GridGeometry(RESOLUTION)
    options = planner.PlanOptions()
    kept = prepared(costmap, options=options)
    plain = prepared(costmap, options=options, landmarks=False)
    pairs = [(cell(geometry.world_to_cell(a["x"], a["y"])), cell(geometry.world_to_cell(b["x"], b["y"])))
             for a, b in queries(LOAD_PAIRS, seed=1)]
    pairs = [(a, b) for a, b in pairs if not kept.blocked(a) and not kept.blocked(b)][:count]
    spec = get_objective("cell_sum")
    began = time.perf_counter()
    table = landmarks.build(plain, spec, 8, True)
    build_s = time.perf_counter() - began
    for start, goal in pairs[:3]:  # the kept grid's 2nd plan starts its build where it pays
        plan_prepared(kept, start, goal, options)
    kept.landmarks.wait()
    variants = {"kept": lambda a, b: plan_prepared(kept, a, b, options),
                "no_landmarks": lambda a, b: plan_prepared(plain, a, b, options),
                "forced_landmarks": lambda a, b: grid_search(plain, a, b, spec, 8, True, landmarks=table)}
    runs = interleaved(variants, pairs)
    return {"pairs": len(pairs), "costs_min_max": [float(np.nanmin(costmap)), float(np.nanmax(costmap))],
            "landmarks_built": kept.landmarks.nbytes > 0, "landmarks_pay": landmarks.pays(plain),
            "forced_build_s": round(build_s, 3), "forced_bytes": table.nbytes if table is not None else 0,
            **{name: summary(run, cores) for name, run in runs.items()}}


def random_case(count: int, cores: int) -> dict:
    import planner
    from planner.planning import plan_prepared, prepared
    from planner.synthetic import random_costmap

    size = 1024
    costmap = random_costmap(size, seed=7).astype(np.float32)
    options = planner.PlanOptions()
    kept = prepared(costmap, options=options)
    plain = prepared(costmap, options=options, landmarks=False)
    rng = np.random.default_rng(7)
    pairs = [(cell(rng.integers(0, size, 2)), cell(rng.integers(0, size, 2))) for _ in range(count)]
    began = time.perf_counter()
    plan_prepared(kept, pairs[0][0], pairs[0][1], options)
    plan_prepared(kept, pairs[1][0], pairs[1][1], options)  # its 2nd plan: the build starts
    kept.landmarks.wait()
    build_s = time.perf_counter() - began
    variants = {"landmarks": lambda a, b: plan_prepared(kept, a, b, options),
                "no_landmarks": lambda a, b: plan_prepared(plain, a, b, options)}
    runs = interleaved(variants, pairs)
    with_, without = summary(runs["landmarks"], cores), summary(runs["no_landmarks"], cores)
    return {"pairs": count, "build_s_with_two_plans": round(build_s, 3), "landmark_bytes": kept.landmarks.nbytes,
            "kept_grid_p99_ms": without["p99_ms"], "kept_grid_landmarks_p99_ms": with_["p99_ms"],
            "landmarks": with_, "no_landmarks": without}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--pairs", type=int, default=300, help="pairs per case")
    parser.add_argument("--costmap", help="bench/service.py's costmap as .npy (default: scored here)")
    args = parser.parse_args()
    import planner

    planner.warm_up()
    cores = len(os.sched_getaffinity(0))
    load = os.getloadavg()
    figures = {"service_512": service_case(service_costmap(args.costmap), args.pairs, cores),
               "random_1024": random_case(max(40, args.pairs // 5), cores),
               "cores": cores, "load_average": load, "load_average_end": os.getloadavg()}
    print(json.dumps(figures, separators=(",", ":")))


if __name__ == "__main__":
    main()
