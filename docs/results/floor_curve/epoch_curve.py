"""Issue 23 round 9, a diagnostic (not product code): how the gap to the floor on
bench/floor_curve.py's validation fold moves epoch by epoch in one training of the default recipe,
beside the training's own validation RMSE (its held-out 20 % of the *training* terrains, what
early stopping reads) — so that stopping rules can be compared on the same trainings.

    python docs/results/floor_curve/epoch_curve.py ROBOT COST SIZE VAL_START CACHE SEEDS EPOCHS [OPTIONS_JSON]

Each training is ``costmodel.train`` of bench/floor_curve.py's training runs with the default
recipe, ``patience`` None (every epoch runs: the same trajectory as the default's up to where its
early stopping ends it) and ``EPOCHS`` epochs. After every epoch the network as it is then (no
shrink fall-back) is scored on the fold's validation poses (``bench/floor_curve.SCORED_WINDOW``,
each window alone at the pose's yaw; the same poses, truth and constant as
bench/floor_curve.py). One JSON line per (seed, epoch): ``inner_val_rmse`` (the training's
validation RMSE), ``floor_gap`` and ``rmse`` on the fold (with the floor's and the constant's).
"""
import json
import sys
from pathlib import Path

import numpy as np
import torch

sys.path.insert(0, str(Path(__file__).resolve().parents[3]))   # the repository root
import costmodel
import costmodel.learn.training as training
from bench import floor_curve as fc
from bench.floor import gap_to_floor
from costmodel.core.robots import get_robot
from costmodel.learn.metrics import heading_inputs, network_predictions
from costmodel.model.features import compute_features
from costmodel.model.samples import corner_windows, extract_samples
from costmodel.sim.truth import scored_poses

robot, cost, size, val_start, cache = sys.argv[1], sys.argv[2], int(sys.argv[3]), int(sys.argv[4]), Path(sys.argv[5])
seeds, epochs = [int(s) for s in sys.argv[6].split(",")], int(sys.argv[7])
options = json.loads(sys.argv[8]) if len(sys.argv) > 8 else {}
label = options.pop("label", "default")
profile = get_robot(robot)
validation = [fc.cached_run(robot, val_start + i, cache, truth_of=cost) for i in range(4)]
pool = [fc.cached_run(robot, val_start + 4 + i, cache)[0] for i in range(size)]
constant = float(extract_samples(pool, channels=profile.channels, window=profile.window, cost=cost).costs.mean())
measured = np.concatenate([run.cost(cost)[scored_poses(run, cost, fc.SCORED_WINDOW)] for run, _ in validation])
truth = np.concatenate([t[cost][scored_poses(run, cost, fc.SCORED_WINDOW)] for run, t in validation])
floor = float(np.sqrt(np.mean((truth - measured) ** 2)))
constant_rmse = float(np.sqrt(np.mean((constant - measured) ** 2)))


def fold_inputs(window: int):
    """Window features and yaws of the fold's scored poses, in bench/floor_curve.py's order."""
    xs, yaws = [], []
    for run, _ in validation:
        keep = scored_poses(run, cost, max(window, fc.SCORED_WINDOW))
        rows, cols = run.pose_cells()
        features = compute_features(run.map.stack(profile.channels), profile.channels, run.map.resolution)
        xs.append(corner_windows(features, rows[keep], cols[keep], window))
        yaws.append(run.trajectory.yaw[keep])
    x = np.concatenate(xs)
    return torch.from_numpy(np.ascontiguousarray(x.transpose(0, 2, 3, 1))).permute(0, 3, 1, 2), np.concatenate(yaws)


original_fit = training.fit
current: dict = {}


def watched_fit(network, train_samples, val_samples, **kwargs):
    """training.fit with a progress hook that scores the network on the fold after each epoch."""
    x, yaw = fold_inputs(train_samples.window)
    basis = heading_inputs(network, yaw)

    def progress(entry: dict) -> None:
        predicted = network_predictions(network, x, basis)
        network.train()
        rmse = float(np.sqrt(np.mean((predicted - measured) ** 2)))
        print(json.dumps({"robot": robot, "cost": cost, "label": label, "runs": size, "val_start": val_start,
                          "seed": current["seed"], "epoch": entry["epoch"], "inner_val_rmse": entry["val_rmse"],
                          "rmse": rmse, "rmse_floor": floor, "rmse_constant": constant_rmse,
                          "floor_gap": gap_to_floor(rmse, floor, constant_rmse)}), flush=True)

    return original_fit(network, train_samples, val_samples, **{**kwargs, "progress": progress})


training.fit = watched_fit
for seed in seeds:
    current["seed"] = seed
    costmodel.train(pool, robot=robot, cost=cost, epochs=epochs, seed=seed, **{"patience": None, **options})
