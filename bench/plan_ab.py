"""bench/plan.py's key plans with the planner of two source trees side by side: fresh processes
alternating, one JSON line.

    git archive main planner | tar -x -C /tmp/main_tree
    python bench/plan_ab.py --base /tmp/main_tree [--rounds 3] [--repeat 5]

Each run is a fresh process importing ``planner`` from its tree, with numba's cache in a fresh
directory of each tree's own (numba keys a kernel's cache by its own file only, so a tree's
``__pycache__`` may hold kernels compiled before a change to a module they inline), filled by
the tree's first run and warmed by one untimed call of each plan: ``--repeat`` timed calls of each key plan of
bench/plan.py, corner to corner, 8-connected — ``random_1024`` (cell_sum and cost_distance),
``open_1024`` (cell_sum), ``oriented_1024`` ([16, 1024, 1024] float32, cost_distance) and
``cached_goal`` (a plan from a random start to a goal whose field is cached) — each call's
process CPU seconds (the figure a loaded machine disturbs least) and wall seconds, medians. Runs
alternate ``base, this, this, base, ...``; the line holds each tree's medians over its runs,
``this_over_base`` CPU and wall ratios per plan, and each run's CPU milliseconds (the spread).
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import tempfile
import time

from tree_ab import alternating_runs, import_from


def one_run(root: str, repeat: int) -> dict[str, dict[str, float]]:
    """Median CPU and wall seconds of each key plan, ``planner`` imported from ``root``."""
    import numpy as np

    planner = import_from(root, "planner")
    from planner.synthetic import open_costmap, random_costmap

    size = 1024
    corner, far = (0, 0), (size - 1, size - 1)
    random_map = random_costmap(size, seed=0).astype(np.float32)
    open_map = open_costmap(size, seed=0).astype(np.float32)
    oriented = np.random.default_rng(1).uniform(1.0, 10.0, (16, size, size)).astype(np.float32)
    cache = planner.FieldCache()
    rng = np.random.default_rng(2)
    planner.plan_to_goal(random_map, [corner], far, cache=cache, costmap_key="random")
    cached_starts = [tuple(int(v) for v in rng.integers(0, size, 2)) for _ in range(repeat + 1)]
    plans = {
        "random_1024_cell_sum": lambda: planner.plan(random_map, corner, far),
        "random_1024_cost_distance": lambda: planner.plan(random_map, corner, far, objective="cost_distance"),
        "open_1024_cell_sum": lambda: planner.plan(open_map, corner, far),
        "oriented_1024_cost_distance": lambda: planner.plan(oriented, corner, far, objective="cost_distance"),
        "cached_goal": lambda: planner.plan_to_goal(random_map, [cached_starts.pop()], far, cache=cache,
                                                    costmap_key="random"),
    }
    out = {}
    for name, call in plans.items():
        call()  # numba's cache loaded, the pooled states made
        walls, cpus = [], []
        for _ in range(repeat):
            wall, cpu = time.perf_counter(), time.process_time()
            call()
            walls.append(time.perf_counter() - wall)
            cpus.append(time.process_time() - cpu)
        out[name] = {"cpu_s": statistics.median(cpus), "wall_s": statistics.median(walls)}
    return out


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--base", required=True, help="the other source tree (e.g. main's, git archive)")
    parser.add_argument("--rounds", type=int, default=3, help="runs of each tree (alternating)")
    parser.add_argument("--repeat", type=int, default=5, help="timed calls of each plan per run")
    parser.add_argument("--child", metavar="ROOT", help=argparse.SUPPRESS)
    args = parser.parse_args()
    if args.child:
        print(json.dumps(one_run(args.child, args.repeat)))
        return
    began = time.perf_counter()
    load_before = open("/proc/loadavg").read().split()[:3]
    with tempfile.TemporaryDirectory(prefix="plan_ab_") as caches:
        # each child imports its own tree only, its kernels compiled from that tree's sources
        runs = alternating_runs(__file__, args.base, args.rounds,
                                lambda tree: ["--base", args.base, "--repeat", str(args.repeat), "--child", tree],
                                lambda name: dict(os.environ, PYTHONPATH="", NUMBA_CACHE_DIR=os.path.join(caches, name)))
    medians = {name: {plan: {unit: statistics.median(run[plan][unit] for run in tree_runs)
                             for unit in ("cpu_s", "wall_s")} for plan in tree_runs[0]}
               for name, tree_runs in runs.items()}
    ratios = {plan: {f"{unit}_ratio": round(medians["this"][plan][unit] / medians["base"][plan][unit], 3)
                     for unit in ("cpu_s", "wall_s")} for plan in medians["this"]}
    per_run = {name: [{plan: round(run[plan]["cpu_s"] * 1000, 3) for plan in run} for run in tree_runs]
               for name, tree_runs in runs.items()}
    print(json.dumps({"rounds": args.rounds, "repeat": args.repeat, **medians, "this_over_base": ratios,
                      "cpu_ms_per_run": per_run,
                      "seconds": round(time.perf_counter() - began, 1),
                      "loadavg_before_after": [load_before, open("/proc/loadavg").read().split()[:3]]}))


if __name__ == "__main__":
    main()
