"""Where a whole-map costmap's time goes: each step of one CPU tile against the matmul of the
same shape, on one thread and on two; one JSON line.

    python bench/dense_layers.py [--size 512] [--rounds 15]

The bench's w = 8 network (``bench/costmap_models.py``) on the first tile that
``map_frame_member_outputs`` cuts from the bench's ``--size``² map for 2 threads (512²: 126 ×
168 outputs), its corner features from the map's cells. Each round, interleaved, so machine
load hits all alike: the tile through ``fused_layers``, each step's thread CPU time taken at
its ``mark``; the same-shape fp32 matmuls of its three linear layers (conv1 as its im2col
GEMM ``[P1, 45] × [45, 32]``, conv2 ``[P2, 128] × [128, 64]``, dense1 ``[P2, 64] × [64, 32]``,
``torch.mm``); the 2048² matmul ``bench/costmap.py``'s fraction is taken against; and a whole
costmap of the map. ``one``: all on one thread (torch single-threaded); ``two``: two Python
threads running the same tile (or matmul) at once, torch single-threaded in each, as a
costmap's tiles run, and the 2048² matmul on two intra-op threads as ``bench/costmap.py``
runs it. Per step: median thread CPU ms, its share of the tile, GFLOP per CPU second (FLOPs
as ``DenseScorer.flops_per_position`` counts them, at the positions the layer computes), over
the same-shape matmul's rate (``of_same_shape``) and over the 2048² rate (``of_matmul``) — with
the L2 strips (``costmodel.model.dense_gemm``) conv2, PReLU2 and dense1 are one step, its rate
over both layers' FLOPs and both matmuls' time;
``tile_of_matmul`` the whole tile's credited FLOPs (its outputs only) over the 2048² rate;
``costmap_of_matmul`` the costmap's (CPU-second based; ``bench/costmap.py``'s
``frac_of_matmul_w8_cpu``) and ``tiles_share`` the share of its CPU seconds that its tiles'
layers take (the median tile's seconds per output times the map's outputs; a one-thread
costmap cuts 168² tiles, so there an estimate).
"""

from __future__ import annotations

import argparse
import json
import math
import os
import statistics
import sys
import threading
import time
from pathlib import Path

import torch

from costmodel.model.dense import DenseScorer, tile_grid
from costmodel.model.dense_features import channels_last_features
from costmodel.model.dense_kernels import fused_layers, fused_steps

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))  # the bench package, when run as a script
from bench.costmap_models import bench_model, costmap_flops, settle_after_matmul, terrain

LINEAR = ("conv1", "conv2", "dense1")


def tile_input(model, terrain_map, rows: int, cols: int) -> torch.Tensor:
    """Channels-last corner features ``[1, C, rows + w - 2, cols + w - 2]`` of the map's first tile."""
    w = model.window
    block = terrain_map.stack(model.channels)[:, :rows + w - 1, :cols + w - 1]
    features = channels_last_features(block, model.channels, terrain_map.resolution, model.scales)
    return torch.from_numpy(features).permute(2, 0, 1)[None]


def shapes(scorer: DenseScorer, rows: int, cols: int) -> dict[str, tuple[int, int, int]]:
    """GEMM shapes ``(M, K, N)`` of the tile's linear layers (M: positions it computes)."""
    p = scorer.params
    c1, c2, d = p["w1"].shape[0], p["w2"].shape[0], p["w3"].shape[0]
    box = scorer.pool_box
    first = (rows + box + 1) * (cols + box + 1)          # conv1: 2 more than conv2 (the max-pool, conv2's 2 × 2)
    second = (rows + box - 1) * (cols + box - 1)          # conv2 and dense1: the box average's input
    return {"conv1": (first, p["w1"][0].numel(), c1), "conv2": (second, p["w2"][0].numel(), c2),
            "dense1": (second, c2, d)}


def one_round(scorer: DenseScorer, x: torch.Tensor, gemms: dict[str, tuple[torch.Tensor, torch.Tensor]]
              ) -> dict[str, float]:
    """Thread CPU seconds of each tile step and each same-shape matmul, in this thread."""
    times: dict[str, float] = {}
    stamp = [time.thread_time()]

    def mark(step: str) -> None:
        now = time.thread_time()
        times[step] = now - stamp[0]
        stamp[0] = now

    began = time.thread_time()
    fused_layers(x, scorer.params, scorer.kernel_params, scorer.pool_box, mark)
    times["tile"] = time.thread_time() - began
    for name, (a, b) in gemms.items():
        began = time.thread_time()
        torch.mm(a, b)
        times[f"matmul_{name}"] = time.thread_time() - began
    return times


def in_threads(count: int, call) -> list[dict[str, float]]:
    """``call()`` in ``count`` Python threads at once (torch single-threaded); their results."""
    results: list[dict[str, float]] = [{} for _ in range(count)]
    start = threading.Barrier(count)

    def run(k: int) -> None:
        # a fresh thread's oneDNN calls take OpenMP's default team (2 here) until torch sets the
        # thread's own count: measured 2 x the thread CPU time and 4 x the process's for a tile
        torch.set_num_threads(1)
        start.wait()
        results[k] = call()

    workers = [threading.Thread(target=run, args=(k,)) for k in range(count)]
    for worker in workers:
        worker.start()
    for worker in workers:
        worker.join()
    return results


def cpu_seconds(call) -> float:
    began = time.process_time()
    call()
    return time.process_time() - began


def figures(threads: int, size: int, rounds: int) -> dict[str, object]:
    """The per-step figures of ``threads`` threads (1 or 2)."""
    model, terrain_map = bench_model("w8"), terrain(size)
    scorer = DenseScorer(model.network, model.window)
    out = size - model.window + 1
    grid = tile_grid(out, out, scorer.tile, 2)
    rows, cols = grid[0][2], grid[0][3]
    x = tile_input(model, terrain_map, rows, cols)
    gemm_shapes = shapes(scorer, rows, cols)
    gemms = {name: (torch.randn(m, k), torch.randn(k, n)) for name, (m, k, n) in gemm_shapes.items()}
    big = (torch.randn(2048, 2048), torch.randn(2048, 2048))
    samples: dict[str, list[float]] = {}
    matmul, costmap = [], []
    torch.set_num_threads(1)
    for k in range(rounds + 1):
        torch.set_num_threads(1)
        rows_of_times = in_threads(threads, lambda: one_round(scorer, x, gemms)) if threads > 1 else [one_round(scorer, x, gemms)]
        torch.set_num_threads(threads)
        big_s = cpu_seconds(lambda: big[0] @ big[1])
        settle_after_matmul()
        map_s = cpu_seconds(lambda: model.costmap(terrain_map))
        if k == 0:
            continue                                     # warm-up: oneDNN primitives, numba's start
        for times in rows_of_times:
            for name, seconds in times.items():
                samples.setdefault(name, []).append(seconds)
        matmul.append(big_s)
        costmap.append(map_s)
    median = {name: statistics.median(values) for name, values in samples.items()}
    matmul_rate = 2 * 2048**3 / statistics.median(matmul) / 1e9          # GFLOP per CPU second
    tile_s = median["tile"]
    steps: dict[str, dict[str, float]] = {}
    for step in fused_steps(scorer.kernel_params):
        entry = {"ms": round(median[step] * 1e3, 3), "share": round(median[step] / tile_s, 3)}
        # the linear layers a step holds (the L2 strips: conv2 and dense1 in one step)
        layers = [name for name in step.split("_") if name in LINEAR]
        if layers:
            flops = sum(2 * math.prod(gemm_shapes[name]) for name in layers)
            rate = flops / median[step] / 1e9
            same = flops / sum(median[f"matmul_{name}"] for name in layers) / 1e9
            entry.update(gflops=round(rate, 1), same_shape_gflops=round(same, 1),
                         of_same_shape=round(rate / same, 3), of_matmul=round(rate / matmul_rate, 3))
        steps[step] = entry
    tile_flops = scorer.flops_per_position() * rows * cols
    map_cpu = statistics.median(costmap)
    return {"tile": [rows, cols], "tile_ms": round(tile_s * 1e3, 3), "steps": steps,
            "gflops_matmul_per_cpu_s": round(matmul_rate, 1),
            "tile_of_matmul": round(tile_flops / tile_s / 1e9 / matmul_rate, 3),
            "costmap_cpu_s": round(map_cpu, 4),
            "costmap_of_matmul": round(costmap_flops(model, size) / map_cpu / 1e9 / matmul_rate, 3),
            "tiles_share": round(tile_s / (rows * cols) * out * out / map_cpu, 3)}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--size", type=int, default=512, help="map side in cells (default 512)")
    parser.add_argument("--rounds", type=int, default=15, help="interleaved rounds (default 15)")
    args = parser.parse_args()
    load_before = os.getloadavg()[0]
    result: dict[str, object] = {"size": args.size, "rounds": args.rounds}
    for threads, name in ((1, "one"), (2, "two")):
        result[name] = figures(threads, args.size, args.rounds)
    result["load_avg"] = [round(load_before, 2), round(os.getloadavg()[0], 2)]
    print(json.dumps(result))


if __name__ == "__main__":
    main()
