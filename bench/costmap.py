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
  cell) / its seconds; ``gflops_matmul``: torch's fp32 2048² matmul rate measured here;
  ``frac_of_matmul_w8``: their ratio;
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
  the keys from ``gflops_matmul`` to ``cpu_seconds_1024_w8`` alone);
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
those 8 calls; other times are medians of 3 (matmul: 5). ``load_avg`` says how busy the
machine was (1-minute load average before and after).
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import torch

from costmodel.learn.recipe import ARCHITECTURE_IDS, DEFAULT_ARCHITECTURES
from costmodel.model.dense import DenseScorer
from costmodel.model.features import feature_channels
from costmodel.model.cost_model import CostModel
from costmodel.model.network import CostNet
from costmodel.core.terrain_map import TerrainMap

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))  # the bench package's helpers, when run as a script
from bench.timing import matmul_gflops, median_cpu_of, median_of, memory_mb, timed  # noqa: E402 - after the sys.path line above
from bench.untrained import heading_model, residual_model, untrained_model  # noqa: E402 - after the sys.path line above

ROBOTS = {"w8": ("scarab2", ["elevation", "a", "b"], 8), "w16": ("spot", ["elevation"], 16)}
def robot_default_architecture(robot: str, cost: str) -> str:
    """What ``costmodel.train`` builds for ``robot``'s ``cost`` (``DEFAULT_ARCHITECTURES``)."""
    return DEFAULT_ARCHITECTURES.get((robot, cost), ARCHITECTURE_IDS[0])


def bench_model(key: str, frame: str = "map", ahead: int = 0, headings: int | None = None) -> CostModel:
    robot, channels, window = ROBOTS[key]
    return untrained_model(robot, channels, window, frame, ahead, headings)


def costmap_flops(model: CostModel, cells: int) -> float:
    """FLOPs of ``model``'s whole-map costmap of a ``cells``² map (one window per interior cell,
    as ``DenseScorer.flops_per_position`` credits a window)."""
    return DenseScorer(model.network, model.window).flops_per_position() * (cells - model.window + 1) ** 2


def heading_figures(big: TerrainMap, device: str) -> dict[str, float]:
    """The heading-aware model's oriented costmaps of ``big`` (K = 1, 16, 64) against the
    unoriented terrex-cnn-v1 costmap, interleaved; and its exactness against single windows."""
    unoriented, model = bench_model("w8"), heading_model("scarab2")
    calls = {"unoriented": lambda: unoriented.costmap(big, device=device),
             "heading_k1": lambda: model.costmap(big, headings=1, device=device),
             "heading_k16": lambda: model.costmap(big, headings=16, device=device),
             "heading_k64": lambda: model.costmap(big, headings=64, device=device),
             "heading_k16_all": lambda: model.costmap(big, heading="all", headings=16, device=device)}
    for call in calls.values():
        call()                                                   # warm-up: oneDNN shapes
    rounds = [{name: timed(call)[0] for name, call in calls.items()} for _ in range(5)]
    seconds = {name: float(np.median([entry[name] for entry in rounds])) for name in calls}
    cpu = {name: median_cpu_of(3, calls[name]) for name in ("unoriented", "heading_k16", "heading_k64")}
    return {**{f"seconds_1024_{name}": round(value, 4) for name, value in seconds.items()},
            "oriented_k16_over_unoriented_cpu": round(cpu["heading_k16"] / cpu["unoriented"], 2),
            "oriented_k64_over_unoriented_cpu": round(cpu["heading_k64"] / cpu["unoriented"], 2),
            "oriented_k16_over_unoriented": round(seconds["heading_k16"] / seconds["unoriented"], 2),
            "oriented_k64_over_unoriented": round(seconds["heading_k64"] / seconds["unoriented"], 2),
            "heading_k16_over_k1": round(seconds["heading_k16"] / seconds["heading_k1"], 2),
            "heading_k64_over_k1": round(seconds["heading_k64"] / seconds["heading_k1"], 2),
            "heading_design": model.card["architecture"]["layers"] | {"window": model.window},
            "max_rel_diff_heading": heading_exactness(model, device)}


def heading_exactness(model, device: str) -> float:
    """:func:`heading_exactness_on_tiles` with the scorer's tiles 128 outputs a side, so that
    its 142-row map holds a seam of two (the default tile is larger)."""
    from costmodel.model import dense as dense_scoring

    tile, dense_scoring.DEFAULT_TILE = dense_scoring.DEFAULT_TILE, 128
    try:
        return heading_exactness_on_tiles(model, device)
    finally:
        dense_scoring.DEFAULT_TILE = tile


def heading_exactness_on_tiles(model, device: str) -> float:
    """Largest relative difference between every bin of the heading-aware costmap and the
    model on each window alone at the bin's heading (K = 1, 5, 16; K = 64: each cell at one
    bin), on a map with unknown cells and a tile seam; inf when the scored cells differ."""
    small = terrain_with_holes(142, 90, model.channels)
    rows, cols = (grid.ravel() for grid in np.indices(small.shape))
    worst = 0.0
    for count in (1, 5, 16, 64):
        stack = model.costmap(small, heading="all", headings=count, device=device)
        pairs = ([(k, None) for k in range(count)] if count < 64 else [(None, (rows * 7 + cols * 3) % count)])
        for k, per_cell in pairs:
            bins = np.full(rows.shape, k) if per_cell is None else per_cell
            reference = model.score_cells(small, rows, cols, yaw=2 * np.pi * bins / count)
            dense = stack[bins, rows, cols]
            if not np.array_equal(np.isnan(reference), np.isnan(dense)):
                return float("inf")
            scored = np.isfinite(reference)
            worst = max(worst, float(np.max(np.abs(dense[scored] - reference[scored]) / reference[scored])))
    return worst


def residual_figures(big: TerrainMap, device: str) -> dict[str, float]:
    """Spot's residual model's costmaps of ``big`` (K = 16, 64; the linear part alone) against
    the unoriented terrex-cnn-v1 costmap of the same window, interleaved; its exactness."""
    from costmodel.core.robots import get_robot

    spot = get_robot("spot")
    layered = TerrainMap({channel: big.layer(channel) for channel in spot.channels}, big.resolution)
    unoriented, model = bench_model("w16"), residual_model("spot")
    head, bins16 = model.head, 2 * np.pi * np.arange(16) / 16
    calls = {"spot_unoriented": lambda: unoriented.costmap(layered, device=device),
             "residual_k16": lambda: model.costmap(layered, headings=16, device=device),
             "residual_k64": lambda: model.costmap(layered, headings=64, device=device),
             "residual_k16_all": lambda: model.costmap(layered, heading="all", headings=16, device=device),
             "residual_linear_k16": lambda: head.bins(head.fields(layered), bins16)}
    for call in calls.values():
        call()                                                   # warm-up: oneDNN shapes, numba's cache
    rounds = [{name: timed(call)[0] for name, call in calls.items()} for _ in range(5)]
    seconds = {name: float(np.median([entry[name] for entry in rounds])) for name in calls}
    return {**{f"seconds_1024_{name}": round(value, 4) for name, value in seconds.items()},
            "residual_k16_over_unoriented": round(seconds["residual_k16"] / seconds["spot_unoriented"], 2),
            "residual_k64_over_unoriented": round(seconds["residual_k64"] / seconds["spot_unoriented"], 2),
            "residual_linear_k16_over_unoriented": round(seconds["residual_linear_k16"] / seconds["spot_unoriented"], 2),
            "max_rel_diff_residual": heading_exactness(model, device)}


def ensemble_figures(big: TerrainMap, device: str, members: int = 5) -> dict[str, float]:
    """An ensemble's mean-and-σ costmap of ``big`` against one member's costmap, interleaved."""
    from costmodel.model.artifact import make_card_like
    from costmodel.model.ensemble import EnsembleNet

    single = bench_model("w8")
    nets = []
    for seed in range(members):
        torch.manual_seed(seed)
        nets.append(CostNet(feature_channels(ROBOTS["w8"][1])))
    network = EnsembleNet(nets)
    card = {**single.card, "ensemble": {"members": members, "seeds": list(range(members)), "sigma_floor": 0.1}}
    ensemble = CostModel(network, make_card_like(network, card))
    single.costmap(big, device=device)
    ensemble.costmap_layers(big, device=device)
    rounds = [(timed(lambda: single.costmap(big, device=device))[0],
               timed(lambda: ensemble.costmap_layers(big, device=device))[0]) for _ in range(5)]
    single_s, ensemble_s = (float(np.median(column)) for column in zip(*rounds))
    return {"seconds_1024_single": round(single_s, 4), f"seconds_1024_ensemble{members}": round(ensemble_s, 4),
            f"ensemble{members}_over_single_1024": round(ensemble_s / single_s, 2)}
def oriented_figures(big: TerrainMap, device: str) -> dict[str, float]:
    """Oriented (K = 16) vs unoriented whole-map scoring of ``big``, interleaved; and the
    oriented path's exactness against per-window scoring at each bin's heading."""
    from costmodel.model.oriented import bin_heading

    unoriented, oriented = bench_model("w8"), bench_model("w8", frame="robot", headings=16)
    unoriented.costmap(big, device=device)
    oriented.costmap(big, device=device)                        # warm-up: kernels, oneDNN shapes
    rounds = [(timed(lambda: unoriented.costmap(big, device=device))[0],
               timed(lambda: oriented.costmap(big, device=device))[0]) for _ in range(5)]
    flat_s, oriented_s = (float(np.median(column)) for column in zip(*rounds))
    flat_cpu = median_cpu_of(3, lambda: unoriented.costmap(big, device=device))
    oriented_cpu = median_cpu_of(1, lambda: oriented.costmap(big, device=device))
    one_bin_s = median_of(3, lambda: oriented.costmap(big, heading=2, device=device))[0]
    max_rel = 0.0
    for key, ahead, count in (("w8", 0, 16), ("w16", 3, 6)):
        model = bench_model(key, frame="robot", ahead=ahead, headings=count)
        small = terrain_with_holes(96, 90, ROBOTS[key][1])
        stack = model.costmap(small, heading="all", device=device)
        rows, cols = (grid.ravel() for grid in np.indices(small.shape))
        for k in range(count):
            reference = model.score_cells(small, rows, cols, yaw=bin_heading(k, count)).reshape(small.shape)
            if not np.array_equal(np.isnan(reference), np.isnan(stack[k])):
                return {"max_rel_diff_oriented": float("inf")}
            scored = np.isfinite(reference)
            max_rel = max(max_rel, float(np.max(np.abs(stack[k][scored] - reference[scored]) / reference[scored])))
    return {"seconds_1024_oriented_k16": round(oriented_s, 4),
            "oriented_k16_over_unoriented_robot_frame": round(oriented_s / flat_s, 2),
            "oriented_k16_over_unoriented_robot_frame_cpu": round(oriented_cpu / flat_cpu, 2),
            "seconds_1024_oriented_one_bin": round(one_bin_s, 4), "max_rel_diff_oriented": max_rel}


def terrain_with_holes(rows: int, cols: int, channels: list[str]) -> TerrainMap:
    """A random-walk map with a block of unknown cells and scattered single ones."""
    rng = np.random.default_rng(1)
    layers = {name: (np.cumsum(rng.normal(0.0, 0.01, (rows, cols)), axis=1) if name == "elevation"
                     else rng.normal(0.0, 20.0, (rows, cols))).astype(np.float32) for name in channels}
    layers["elevation"][30:34, 40:45] = np.nan
    layers["elevation"][rng.integers(0, rows, 40), rng.integers(0, cols, 40)] = np.nan
    return TerrainMap(layers, 0.075, origin_x=-2.3, origin_y=1.1)


DEFAULT_KINDS = {"terrex-cnn-v1": "_thesis", "terrex-fourier-v1": "_default_heading",
                 "terrex-residual-v1": "_default_residual"}


def default_figures(big: TerrainMap, device: str, architecture: str | None = None) -> dict[str, object]:
    """The default costmap of ``big`` by each robot's default model (``architecture``: that one
    for every robot), with its map-frame ``terrex-cnn-v1``, heading-aware and residual models'."""
    from costmodel.core.robots import ROBOTS as PROFILES

    chosen = {name: architecture or robot_default_architecture(name, p.default_cost) for name, p in PROFILES.items()}
    figures: dict[str, object] = {"default_architecture": chosen}
    by_robot: dict[str, dict[str, float]] = {}
    for kind, suffix in DEFAULT_KINDS.items():
        seconds, cpu_seconds = {}, {}
        for name, profile in PROFILES.items():
            layered = TerrainMap({channel: big.layer(channel) for channel in profile.channels}, big.resolution)
            model = (heading_model(name) if kind == "terrex-fourier-v1" else residual_model(name)
                     if kind == "terrex-residual-v1" else
                     untrained_model(name, list(profile.channels), profile.window, profile.window_frame,
                                     profile.window_ahead if profile.window_frame == "robot" else 0))
            model.costmap(layered, device=device)
            seconds[name] = round(median_of(3, lambda: model.costmap(layered, device=device))[0], 4)  # noqa: B023 - called in this iteration
            cpu_seconds[name] = round(median_cpu_of(3, lambda: model.costmap(layered, device=device)), 4)  # noqa: B023 - as above
        by_robot[f"seconds_1024{suffix}_by_robot"] = seconds
        by_robot[f"cpu_seconds_1024{suffix}_by_robot"] = cpu_seconds
    for key in ("seconds", "cpu_seconds"):
        by_robot[f"{key}_1024_default_by_robot"] = {
            name: by_robot[f"{key}_1024{DEFAULT_KINDS[kind]}_by_robot"][name] for name, kind in chosen.items()}
    figures.update(by_robot)
    figures["seconds_1024_default_heading"] = max(by_robot["seconds_1024_default_heading_by_robot"].values())
    figures["seconds_1024_default"] = max(by_robot["seconds_1024_default_by_robot"].values())
    return figures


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


def terrain(cells: int) -> TerrainMap:
    from costmodel.sim import generate_terrain

    return generate_terrain(0, size_m=cells * 0.075).map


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
    matmul_wall, matmul_cpu = matmul_gflops()
    figures["gflops_matmul"] = round(matmul_wall, 2)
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
    figures["frac_of_matmul_w8"] = round(figures["gflops_dense_w8"] / figures["gflops_matmul"], 3)
    model = bench_model("w8")
    flops = costmap_flops(model, args.size)
    dense_cpu = median_cpu_of(3, lambda: model.costmap(terrain_map, device=args.device))
    figures["frac_of_matmul_w8_cpu"] = round(flops / dense_cpu / 1e9 / matmul_cpu, 3)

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
