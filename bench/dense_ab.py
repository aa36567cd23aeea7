"""Whole-map costmaps of two source trees side by side: fresh processes alternating, one JSON line.

    git archive main | tar -x -C /tmp/main_tree
    python bench/dense_ab.py --base /tmp/main_tree [--size 512] [--rounds 3] [--threads 2]

Each run is a fresh process importing ``costmodel`` from its tree (so process-wide state, such
as glibc's heap thresholds, is each tree's own): 2 warm-up calls, then 6 timed calls of
``model.costmap`` of the bench's w = 8 network on the bench's simulated map (wall and process
CPU seconds, medians), and the fp32 2048² matmul rate of the same process; the fraction of the
matmul rate as ``bench/costmap.py`` computes it (FLOPs: ``bench.costmap_models.costmap_flops``). Runs alternate ``base, this, this, base, ...``; the line
holds each tree's medians over its runs and ``this_over_base`` ratios of wall and CPU seconds.
"""

from __future__ import annotations

import argparse
import json
import os
import time

import numpy as np
from tree_ab import alternating_runs, import_from


def one_run(root: str, size: int, threads: int) -> dict[str, float]:
    """The timings of one process whose ``costmodel`` and ``bench`` come from ``root``."""
    import torch

    torch.set_num_threads(threads)
    import_from(root, "costmodel")
    from bench.costmap_models import bench_model, costmap_flops, terrain
    from bench.timing import matmul_gflops

    terrain_map, model = terrain(size), bench_model("w8")
    for _ in range(2):
        model.costmap(terrain_map)
    walls, cpus = [], []
    for _ in range(6):
        wall, cpu = time.perf_counter(), time.process_time()
        model.costmap(terrain_map)
        walls.append(time.perf_counter() - wall)
        cpus.append(time.process_time() - cpu)
    matmul_wall, matmul_cpu = matmul_gflops()
    flops = costmap_flops(model, size)
    wall_s, cpu_s = float(np.median(walls)), float(np.median(cpus))
    return {"seconds": wall_s, "cpu_seconds": cpu_s, "frac_of_matmul": flops / wall_s / 1e9 / matmul_wall,
            "frac_of_matmul_cpu": flops / cpu_s / 1e9 / matmul_cpu, "gflops_matmul": matmul_wall}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--base", required=True, help="the other source tree (e.g. main's, from git archive)")
    parser.add_argument("--size", type=int, default=512, help="map side in cells (default 512)")
    parser.add_argument("--rounds", type=int, default=3, help="runs of each tree (default 3)")
    parser.add_argument("--threads", type=int, default=2, help="torch CPU threads (default 2)")
    parser.add_argument("--run", help=argparse.SUPPRESS)
    args = parser.parse_args()
    if args.run:
        print(json.dumps(one_run(args.run, args.size, args.threads)))
        return
    load_before = os.getloadavg()[0]
    runs = alternating_runs(__file__, args.base, args.rounds, lambda tree: [
        "--base", args.base, "--size", str(args.size), "--threads", str(args.threads), "--run", tree])
    medians = {name: {key: round(float(np.median([run[key] for run in rows])), 4) for key in rows[0]}
               for name, rows in runs.items()}
    print(json.dumps({"size": args.size, "threads": args.threads, "rounds": args.rounds, **medians,
                      "this_over_base": {key: round(medians["this"][key] / medians["base"][key], 3)
                                         for key in ("seconds", "cpu_seconds")},
                      "load_avg": [round(load_before, 2), round(os.getloadavg()[0], 2)]}))


if __name__ == "__main__":
    main()
