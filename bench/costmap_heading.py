"""bench/costmap.py's heading-aware, residual, ensemble, oriented and default-profile figures
(the keys its docstring lists from ``ensemble5_over_single_1024`` on), each measured against its
unoriented baseline, interleaved."""

from __future__ import annotations

import numpy as np
import torch

from costmodel.core.terrain_map import TerrainMap
from costmodel.model.cost_model import CostModel
from costmodel.model.features import feature_channels
from costmodel.model.network import CostNet

from bench.costmap_models import ROBOTS, bench_model, robot_default_architecture
from bench.timing import median_cpu_of, median_of, timed
from bench.untrained import heading_model, residual_model, untrained_model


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


