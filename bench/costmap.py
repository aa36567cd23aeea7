"""Whole-map costmaps vs per-window scoring, side by side in one run; prints one JSON line.

    python bench/costmap.py --json [--threads 2] [--device cpu]
    python bench/costmap.py --figures docs/figures        # model_learning_curve.png, model_costmap.png,
                                                          # model_oriented_costmap.png

On a simulated 512 × 512 map (0.075 m cells, ~38 m square) it scores every cell twice with
the same untrained terrex-cnn-v1 model (timing does not depend on the weights):
``CostModel.score_cells`` (each window cut out, its features computed and the network run on
it alone, batched) and ``CostModel.costmap`` (the fully convolutional form), for scarab2
(w = 8, elevation + a + b) and spot (w = 16, elevation). Keys:

* ``speedup_w8``, ``speedup_w16``: per-window seconds / whole-map seconds;
* ``max_rel_diff``: the largest relative difference between the two on any scored cell;
* ``gflops_dense_w8``: FLOPs of whole-map scoring (counted from the layer shapes, per scored
  cell) / its seconds; ``frac_of_matmul_w8``: the w = 8 costmap's FLOP rate over torch's fp32
  2048² matmul rate, the two timed in the same 9 rounds (a matmul, then a costmap once the
  matmul's OpenMP threads have stopped spinning, ``settle_after_matmul``) and the
  key the median of the rounds' ratios (``frac_of_matmul_w8_rounds`` each, ``gflops_matmul``
  the median matmul rate): robust to the machine's moment, which moved the matmul rate by
  1.3 × between two quiet runs (:func:`matmul_fraction`);
* ``seconds_1024_w8``: whole-map scoring of a 1024 × 1024 map;
* ``ensemble5_over_single_1024``: the costmap of a 1024² map by an ensemble of 5 scarab2
  networks (``costmodel.model.ensemble``: mean and σ, ``CostModel.costmap_layers``) over the costmap
  of one of them, interleaved (5 rounds of one each; medians ``seconds_1024_single`` and
  ``seconds_1024_ensemble5``);
* ``oriented_k16_over_unoriented``, ``oriented_k64_over_unoriented``: the oriented costmap
  (the default ``heading="min"`` over K = 16 and K = 64 bins) of a 1024² map by the
  heading-aware ``terrex-fourier-v1`` model (``costmodel.model.heading_model``) with scarab2's
  design (``costmodel.model.fourier.heading_design``) over the unoriented costmap of the
  ``terrex-cnn-v1`` network with scarab2's map-frame window (what a default costmap costs
  today), interleaved (5 rounds of one each; medians ``seconds_1024_unoriented``,
  ``seconds_1024_heading_k1``, ``seconds_1024_heading_k16``, ``seconds_1024_heading_k64``,
  ``seconds_1024_heading_k16_all`` for ``heading="all"``; ``..._cpu``: in CPU seconds of the
  process, median of 3 calls); ``heading_k16_over_k1`` and
  ``heading_k64_over_k1``: over the same model's own one-bin costmap (its trunk alone);
* ``oriented_k16_over_unoriented_robot_frame``: the same for robot-frame ``terrex-cnn-v1``
  windows (the map resampled and the network rerun per bin; medians
  ``seconds_1024_oriented_k16``; ``..._cpu``: in CPU seconds, median of 3 calls and 1);
  ``seconds_1024_oriented_one_bin``: one bin at 45° (``heading=2``);
* ``max_rel_diff_heading``: the largest relative difference between the heading-aware costmap
  (every bin of K = 1, 5, 16, 64) and ``HeadingModel.score_cells`` at each bin's heading on
  any scored cell of a 142 × 90 map with unknown cells and a tile seam (K = 64: each cell
  at one bin); ``max_rel_diff_oriented`` the same for robot-frame ``terrex-cnn-v1`` windows
  (96 × 90 map; w = 8, K = 16; w = 16, K = 6, 3 cells ahead);
* ``residual_k16_over_unoriented``, ``residual_k64_over_unoriented``: Spot's
  ``terrex-residual-v1`` model (``costmodel.model.residual``: its map-frame network once, the
  heading-aware linear part per bin; ``heading="min"`` over K = 16 and 64 bins) over the
  unoriented ``terrex-cnn-v1`` costmap of the same 16-cell window, interleaved (5 rounds;
  medians ``seconds_1024_spot_unoriented``, ``seconds_1024_residual_k16``, ``..._k64``,
  ``..._k16_all``); ``residual_linear_k16_over_unoriented``: its linear part alone (the map's
  fields and 16 bins, ``seconds_1024_residual_linear_k16``); ``max_rel_diff_residual``: its
  exactness as ``max_rel_diff_heading`` (``--only residual``: these keys alone; ``--only dense``:
  the map-frame whole-map keys, up to ``cpu_seconds_1024_w8``, alone);
* ``seconds_1024_default``: the default costmap (``model.costmap(map)``) of a 1024² map by a
  model with each robot's default profile (channels, window, frame, as ``costmodel.train``
  builds it; the architecture of its default cost, ``costmodel.learn.recipe.DEFAULT_ARCHITECTURES``
  — scarab2's heading-aware, with ``heading="min"`` over its card's K bins — or
  ``--default-architecture`` for every robot), the largest over the robots; ``seconds_1024_default_by_robot`` each (median of 3;
  ``cpu_seconds_1024_default_by_robot`` in CPU seconds); ``seconds_1024_default_heading``
  and ``..._by_robot``: the same with each robot's heading-aware model (its card's K bins,
  ``heading="min"``), what the default costs once it switches; ``seconds_1024_default_residual_by_robot``
  the same with each robot's ``terrex-residual-v1`` model (16 bins, ``heading="min"``);
* ``cpu_seconds_1024_w8``, ``frac_of_matmul_w8_cpu``: the same from CPU seconds of this
  process (all threads) instead of wall seconds — on a machine shared with other work, wall
  times are inflated by waiting for a core, CPU seconds much less;
* ``peak_rss_mb_2048_w8``: peak resident memory of a fresh process scoring a 2048² map
  (``rss_mb_before_2048_w8``: its peak before scoring, i.e. Python + torch + the map);
* ``seconds_epoch_20runs``: one training epoch (``training.fit``) over the samples of 20
  simulated scarab2 runs (``samples_20runs`` of them), the median of epochs 2-4;
  ``seconds_first_epoch_20runs``: the first (oneDNN set-up included);
  ``seconds_samples_20runs``: extracting those samples from the runs.

The machine is shared, so the two are measured interleaved: per-window scoring runs in 8 bands
of rows, each band preceded by one whole-map scoring, and the whole-map time is the median of
those 8 calls; other times are medians of 3. ``load_avg`` says how busy the
machine was (1-minute load average before and after).
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import torch

from costmodel.learn.recipe import ARCHITECTURE_IDS
from costmodel.model.cost_model import CostModel
from costmodel.core.terrain_map import TerrainMap

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))  # the bench package's helpers, when run as a script
from bench.costmap_heading import (default_figures, ensemble_figures, heading_figures,  # noqa: E402 - after the sys.path line above
                                   oriented_figures, residual_figures)
from bench.costmap_models import ROBOTS, bench_model, costmap_flops, settle_after_matmul, terrain  # noqa: E402 - after the sys.path line above
from bench.timing import median_cpu_of, median_of, memory_mb, timed  # noqa: E402 - after the sys.path line above


def side_by_side(model: CostModel, terrain_map: TerrainMap, device: str, chunks: int = 8):
    """Per-window scoring of every cell, in ``chunks`` bands of rows, each band preceded by one
    whole-map scoring, so both see the same machine load. Returns (median whole-map seconds,
    total per-window seconds, costmap, per-window costs)."""
    model.costmap(terrain_map, device=device)                   # warm-up: oneDNN primitives
    height, width = terrain_map.shape
    windows = np.empty((height, width), dtype=np.float32)
    dense_times, window_s = [], 0.0
    for band in np.array_split(np.arange(height), chunks):
        seconds, dense = timed(lambda: model.costmap(terrain_map, device=device))
        dense_times.append(seconds)
        rows, cols = (grid.ravel() for grid in np.meshgrid(band, np.arange(width), indexing="ij"))
        seconds, scored = timed(lambda: model.score_cells(terrain_map, rows, cols))  # noqa: B023 - called in this iteration
        window_s += seconds
        windows[band] = scored.reshape(band.size, width)
    return float(np.median(dense_times)), window_s, dense, windows




def matmul_fraction(model: CostModel, terrain_map: TerrainMap, device: str, rounds: int = 9,
                    size: int = 2048) -> dict[str, object]:
    """``model``'s whole-map FLOP rate on ``terrain_map`` over torch's fp32 ``size``² matmul rate,
    the two timed in the same rounds (a matmul, then a costmap once the matmul's threads are idle,
    :func:`~bench.costmap_models.settle_after_matmul`; ``rounds`` times): each round's
    ratio sees one moment of the machine, and the keys are their medians (the matmul rate moved by
    1.3 × between round 9's two quiet runs while the costmap's time did not: medians taken apart
    made the fraction follow the reference). Wall and CPU seconds (this process's, all threads)."""
    a, b = torch.randn(size, size), torch.randn(size, size)
    matmul_flops, flops = 2.0 * size**3, costmap_flops(model, terrain_map.shape[0])
    a @ b
    model.costmap(terrain_map, device=device)
    wall, cpu, rates = [], [], []
    for _ in range(rounds):
        matmul_s, matmul_cpu = _wall_and_cpu(lambda: a @ b)
        settle_after_matmul()
        dense_s, dense_cpu = _wall_and_cpu(lambda: model.costmap(terrain_map, device=device))
        wall.append(matmul_s / matmul_flops * flops / dense_s)
        cpu.append(matmul_cpu / matmul_flops * flops / dense_cpu)
        rates.append(matmul_flops / matmul_s / 1e9)
    return {"gflops_matmul": round(statistics.median(rates), 2), "frac_of_matmul_w8": round(statistics.median(wall), 3),
            "frac_of_matmul_w8_cpu": round(statistics.median(cpu), 3),
            "frac_of_matmul_w8_rounds": [round(value, 3) for value in wall]}


def _wall_and_cpu(call) -> tuple[float, float]:
    """Wall and CPU seconds (this process's) of one ``call()``."""
    began, cpu_began = time.perf_counter(), time.process_time()
    call()
    return time.perf_counter() - began, time.process_time() - cpu_began


def peak_child(cells: int, device: str) -> None:
    """Score one ``cells``² map in this (fresh) process; print RSS before and at the peak."""
    rng = np.random.default_rng(0)
    shape = (cells, cells)
    layers = {"elevation": np.cumsum(rng.standard_normal(shape, dtype=np.float32), axis=1) * np.float32(0.01),
              "a": rng.standard_normal(shape, dtype=np.float32) * np.float32(10),
              "b": rng.standard_normal(shape, dtype=np.float32) * np.float32(10)}
    terrain_map = TerrainMap(layers, 0.075)
    model = bench_model("w8")
    before = memory_mb("VmHWM")
    model.costmap(terrain_map, device=device)
    print(json.dumps({"before": before, "peak": memory_mb("VmHWM")}))


def training_figures() -> dict[str, float]:
    """Epoch time of training on the samples of 20 simulated scarab2 runs."""
    from costmodel.model.samples import extract_samples
    from costmodel.sim import simulate_runs
    from costmodel.learn.fit import fit

    runs = simulate_runs("scarab2", 20, 0)
    started = time.perf_counter()
    samples = extract_samples(runs, channels=["elevation", "a", "b"], window=8, cost="velocity")
    extract_s = time.perf_counter() - started
    net = bench_model("w8").network
    stamps = [time.perf_counter()]
    fit(net, samples, None, epochs=4, seed=0, progress=lambda entry: stamps.append(time.perf_counter()))
    epochs = np.diff(stamps)
    return {"samples_20runs": len(samples), "seconds_samples_20runs": round(extract_s, 3),
            "seconds_first_epoch_20runs": round(float(epochs[0]), 3),
            "seconds_epoch_20runs": round(float(np.median(epochs[1:])), 3)}


def write_figures(folder: str) -> None:
    """docs figures: learning curve and costmap (with the driven path) of a scarab2 velocity
    model trained on 16 simulated runs for 60 epochs, the costmap on a held-out run; and the
    oriented costmap (4 of K = 16 heading bins) of the same recipe with robot-frame windows."""
    from costmodel.render import costmap_figure, heading_costmaps_figure
    from costmodel.sim import simulate_runs
    from costmodel.learn.training import train
    from costmodel.render import plot_learning_curve

    runs = simulate_runs("scarab2", 18, 0)
    model = train(runs[:16], robot="scarab2", cost="velocity", epochs=60, seed=0, val_runs=runs[16:17])
    plot_learning_curve(model.card["learning_curve"], os.path.join(folder, "model_learning_curve.png"),
                        title="scarab2 velocity, 16 simulated runs")
    test = runs[17]
    costmap_figure(test.map, model.costmap(test.map), model, os.path.join(folder, "model_costmap.png"), test)
    oriented = train(runs[:16], robot="scarab2", cost="velocity", epochs=60, seed=0, val_runs=runs[16:17],
                     window_frame="robot", name="scarab2-velocity-robot-frame")
    heading_costmaps_figure(test.map, oriented.costmap(test.map, heading="all"), oriented,
                          os.path.join(folder, "model_oriented_costmap.png"), test, bins=[0, 4, 8, 12])
    curve = oriented.card["learning_curve"]
    print(json.dumps({"map_frame_val_rmse": model.card["learning_curve"]["val_rmse"][-1],
                      "robot_frame_val_rmse": curve["val_rmse"][-1]}))


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--json", action="store_true", help="print the figures as one JSON line")
    parser.add_argument("--threads", type=int, default=2, help="torch CPU threads (default 2)")
    parser.add_argument("--device", default="cpu", help="torch device for whole-map scoring (default cpu)")
    parser.add_argument("--size", type=int, default=512, help="map side in cells (default 512)")
    parser.add_argument("--figures", metavar="DIR", help="only draw the docs figures model_*.png into DIR")
    parser.add_argument("--default-architecture", choices=ARCHITECTURE_IDS, default=None,
                        help="the architecture seconds_1024_default measures for every robot (default: each "
                             "robot's for its default cost)")
    parser.add_argument("--only", choices=("heading", "residual", "dense"),
                        help="only the heading-aware figures (and the default's), only the residual model's, or only "
                             "the map-frame whole-map keys (up to cpu_seconds_1024_w8)")
    parser.add_argument("--peak-child", type=int, help=argparse.SUPPRESS)
    args = parser.parse_args()
    torch.set_num_threads(args.threads)
    if args.figures:
        write_figures(args.figures)
        return
    if args.peak_child:
        peak_child(args.peak_child, args.device)
        return

    figures: dict[str, object] = {"threads": args.threads, "device": args.device, "map_cells": args.size}
    load_before = os.getloadavg()[0]
    if args.only == "residual":
        figures.update(residual_figures(terrain(1024), args.device))
        figures["load_avg"] = [round(load_before, 2), round(os.getloadavg()[0], 2)]
        print(json.dumps(figures))
        return
    if args.only == "heading":
        big = terrain(1024)
        figures.update(heading_figures(big, args.device))
        figures.update(default_figures(big, args.device, args.default_architecture))
        figures["load_avg"] = [round(load_before, 2), round(os.getloadavg()[0], 2)]
        print(json.dumps(figures))
        return
    terrain_map = terrain(args.size)
    max_rel = 0.0
    for key in ROBOTS:
        model = bench_model(key)
        dense_s, window_s, dense, windows = side_by_side(model, terrain_map, args.device)
        if not np.array_equal(np.isnan(dense), np.isnan(windows)):
            max_rel = float("inf")
        scored = np.isfinite(windows)
        max_rel = max(max_rel, float(np.max(np.abs(dense[scored] - windows[scored]) / np.abs(windows[scored]))))
        flops = costmap_flops(model, args.size)
        figures[f"seconds_dense_{key}"] = round(dense_s, 4)
        figures[f"seconds_window_{key}"] = round(window_s, 3)
        figures[f"speedup_{key}"] = round(window_s / dense_s, 2)
        figures[f"gflops_dense_{key}"] = round(flops / dense_s / 1e9, 2)
    figures["max_rel_diff"] = max_rel
    figures.update(matmul_fraction(bench_model("w8"), terrain_map, args.device))

    big = terrain(1024)
    model = bench_model("w8")
    model.costmap(big, device=args.device)
    figures["seconds_1024_w8"] = round(median_of(3, lambda: model.costmap(big, device=args.device))[0], 4)
    figures["cpu_seconds_1024_w8"] = round(median_cpu_of(3, lambda: model.costmap(big, device=args.device)), 4)
    if args.only == "dense":
        figures["load_avg"] = [round(load_before, 2), round(os.getloadavg()[0], 2)]
        print(json.dumps(figures))
        return
    figures.update(ensemble_figures(big, args.device))
    figures.update(heading_figures(big, args.device))
    figures.update(oriented_figures(big, args.device))
    figures.update(default_figures(big, args.device, args.default_architecture))

    child = subprocess.run([sys.executable, __file__, "--peak-child", "2048", "--threads", str(args.threads),
                            "--device", args.device], capture_output=True, text=True, check=True)
    memory = json.loads(child.stdout.strip().splitlines()[-1])
    figures["rss_mb_before_2048_w8"] = round(memory["before"], 1)
    figures["peak_rss_mb_2048_w8"] = round(memory["peak"], 1)
    figures.update(training_figures())
    figures["load_avg"] = [round(load_before, 2), round(os.getloadavg()[0], 2)]
    if args.json:
        print(json.dumps(figures))
    else:
        for name, value in figures.items():
            print(f"{name:24s} {value}")


if __name__ == "__main__":
    main()
