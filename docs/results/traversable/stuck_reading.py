"""Why is the classifier's P low on the steps where the planned paths get stuck? How the planner
reads P against ``stuck_mask``, on bench/paths.py's training terrain only (issue 28, round 9):

    python docs/results/traversable/stuck_reading.py ROBOT [--planning] [--cache DIR]

The cross-fitted classifiers of bench/p_max_choice.py (round 9: each trained on half of the
bench's training runs; round 10: on 4 of 5 parts, scoring the fifth's terrain seeds; observed as
the bench observes its terrains) give P on every cell and heading bin; ``stuck_mask`` on the same
bins is the truth. ``--planning``: instead, the classifier bench/paths.py plans with (all 20
training runs) on 20 further terrains of the training family (i = 20 … 39, which no classifier
trained on; never a test seed) — the level of P the chosen p_max is applied to. ``--cache``:
bench/paths.py's, to reuse its stored classifiers.
Readings of P scored against it (AUC, P's quantiles on the stuck (bin, cell)s and elsewhere,
the share of each above the p_max grid's values):

* ``own``: the (bin, cell) itself — what the planner reads (its move's bin at the cells it
  leaves and enters);
* ``shift_k``: the bins turned by k (k = 1, K/4, K/2, −K/4): a heading convention that differs
  between the classifier's bins and the truth's would rank better turned;
* ``footprint_max``: the largest P in the bin over the robot's footprint (length × width, turned
  to the bin's heading) centred on the cell — the cells the robot covers there;
* ``heading_max``: the largest P over the cell's bins.

Prints one JSON line; never a test terrain; nothing is chosen."""
import argparse
import json
import time
from pathlib import Path

import numpy as np
from scipy import ndimage

from bench.path_models import TRAIN_SEED, Settings, train_terrain_seeds, training_runs
from bench.p_max_choice import cross_fitted_classifiers
from bench.paths import mapped
from bench.stuck_paths import P_MAX_GRID, cached_classifier, p_stuck_layer
from costmodel.core.robots import get_robot
from costmodel.learn.metrics import auc
from costmodel.sim import generate_terrain, stuck_mask
from costmodel.sim.seeds import derived_seed


def footprint_kernel(length_m: float, width_m: float, heading: float, resolution: float) -> np.ndarray:
    """The cells of a ``length × width`` rectangle turned to ``heading`` (radians, from +x)."""
    half = int(np.ceil(np.hypot(length_m, width_m) / 2 / resolution))
    rows, cols = np.mgrid[-half:half + 1, -half:half + 1] * resolution
    along = cols * np.cos(heading) + rows * np.sin(heading)
    across = -cols * np.sin(heading) + rows * np.cos(heading)
    return (np.abs(along) <= length_m / 2) & (np.abs(across) <= width_m / 2)


def footprint_max(p: np.ndarray, robot: str, resolution: float) -> np.ndarray:
    """Per bin, the largest P over the robot's footprint turned to the bin's heading."""
    length, width = get_robot(robot).footprint
    known = np.nan_to_num(p, nan=0.0)
    out = np.stack([ndimage.maximum_filter(known[k], footprint=footprint_kernel(length, width, 2 * np.pi * k / p.shape[0],
                                                                                resolution), mode="nearest")
                    for k in range(p.shape[0])])
    return np.where(np.isnan(p), np.nan, out)


def figures(p: np.ndarray, truth: np.ndarray) -> dict:
    keep = np.isfinite(p)
    at, other = p[keep & truth], p[keep & ~truth]
    quantiles = (0.1, 0.5, 0.9)
    return {"auc": auc(np.concatenate([at, other]), np.concatenate([np.ones(at.size), np.zeros(other.size)])),
            "stuck_quantiles": np.quantile(at, quantiles).round(3).tolist(),
            "other_quantiles": np.quantile(other, quantiles).round(3).tolist(),
            "share_above": {str(t): [round(float((at > t).mean()), 4), round(float((other > t).mean()), 4)]
                            for t in P_MAX_GRID}}


def scored_terrains(robot: str, settings: Settings, planning: bool, cache: Path | None):
    """``(classifier, seed)`` pairs: the cross-fitted ones of bench/p_max_choice.py, or with
    ``planning`` the bench's planning classifier on the held-out training-family terrains."""
    runs = training_runs(robot, settings)
    if not planning:
        yield from cross_fitted_classifiers(settings, robot, runs, train_terrain_seeds(settings), cache)
        return
    classifier, _ = cached_classifier(settings, robot, lambda: runs, cache, lambda text: None)
    for i in range(settings.train_runs, 2 * settings.train_runs):
        yield classifier, derived_seed(TRAIN_SEED, "runs", i)


if __name__ == "__main__":
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("robot")
    parser.add_argument("--planning", action="store_true")
    parser.add_argument("--cache", type=Path)
    args = parser.parse_args()
    robot, settings, began = args.robot, Settings(), time.perf_counter()
    if args.planning and set(settings.seeds) & {derived_seed(TRAIN_SEED, "runs", i) for i in range(20, 40)}:
        raise SystemExit("a held-out training terrain is a test seed")
    readings: dict[str, list] = {}
    truths = []
    for classifier, seed in scored_terrains(robot, settings, args.planning, args.cache):
        terrain = generate_terrain(seed, size_m=settings.size_m)
        p = p_stuck_layer(classifier, mapped(terrain, robot, seed))
        bins = p.shape[0]
        truths.append(stuck_mask(terrain, robot, bins).reshape(-1))
        variants = {"own": p, "footprint_max": footprint_max(p, robot, terrain.map.resolution),
                    "heading_max": np.broadcast_to(np.nanmax(p, axis=0), p.shape),
                    **{f"shift_{k}": np.roll(p, k, axis=0) for k in (1, bins // 4, bins // 2, -bins // 4)}}
        for name, value in variants.items():
            readings.setdefault(name, []).append(np.asarray(value).reshape(-1))
    truth = np.concatenate(truths)
    print(json.dumps({"robot": robot, "classifiers": "planning" if args.planning else "cross-fitted",
                      "cells_bins": int(truth.size), "stuck_share": round(float(truth.mean()), 4),
                      **{name: figures(np.concatenate(parts), truth) for name, parts in readings.items()},
                      "seconds": round(time.perf_counter() - began, 1)}))
