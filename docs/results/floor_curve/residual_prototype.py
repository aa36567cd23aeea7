"""Step 2 prototype (not product code): the network as a residual over the fitted linear
geometric baseline, measured by the same inner cross-validation as bench/floor_curve.py.

    python docs/results/floor_curve/residual_prototype.py ROBOT COST SIZES [OPTIONS_JSON] [LABEL]

(VAL, EPOCHS in the environment: validation terrains, most epochs; default 4, 100.)

The linear baseline is fitted on the training runs' poses; the network (costmodel.train, the
default recipe + OPTIONS) is trained on the shifted residual r = y − lin(pose) + level (level: the
training mean, so r stays a positive cost near it) with the MSE loss, which minimises exactly
(y − (lin + net − level))²; the shrink fall-back then pulls the network toward its constant, i.e.
the whole model toward the linear baseline. Prediction: lin(pose) + net(window at yaw) − level.
One JSON line per size, the same keys as bench/floor_curve.py (label "residual").
"""
import dataclasses
import json
import os
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[3]))   # the repository root
import costmodel
from bench import floor_curve as fc
from costmodel.core.robots import get_robot
from costmodel.experiments.geometric import pose_features
from costmodel.model.samples import extract_samples
from costmodel.sim.truth import pose_truth, scored_poses

robot, cost, sizes = sys.argv[1], sys.argv[2], [int(s) for s in sys.argv[3].split(",")]
options = json.loads(sys.argv[4]) if len(sys.argv) > 4 else {}
label = sys.argv[5] if len(sys.argv) > 5 else "residual"
val, epochs = int(os.environ.get("VAL", 4)), int(os.environ.get("EPOCHS", 100))
validation = []
for index in range(val):
    terrain, run = fc.terrain_run(robot, index)
    validation.append((run, pose_truth(terrain, run, methods=[cost], draws=fc.POSE_TRUTH_DRAWS)))
pool = [fc.terrain_run(robot, val + i)[1] for i in range(max(sizes))]
profile = get_robot(robot)


class Shifted:
    """model + linear baseline − level, scored like a model (what fc.gaps calls)."""

    def __init__(self, model, baseline, level):
        self.model, self.baseline, self.level, self.window = model, baseline, level, model.window
        self.run = None

    def score_cells(self, terrain, rows, cols, yaw):
        net = self.model.score_cells(terrain, rows, cols, yaw=yaw)
        keep = scored_poses(self.run, cost, max(self.window, fc.SCORED_WINDOW))
        return self.baseline.predict(pose_features(self.run)[keep]) + net - self.level


for size in sizes:
    train_runs = pool[:size]
    constant = float(extract_samples(train_runs, channels=profile.channels, window=profile.window,
                                     cost=cost).costs.mean())
    baseline = fc.linear_baseline(train_runs, cost)
    level = float(np.mean(np.concatenate([r.cost(cost) for r in train_runs])))
    shifted_runs = []
    for run in train_runs:
        y = run.cost(cost)
        r = y - baseline.predict(pose_features(run)) + level
        r = np.where(np.isfinite(y) & (y > 0), np.maximum(r, 1e-3), y)
        shifted_runs.append(dataclasses.replace(run, costs={**run.costs, cost: r}))
    began = time.perf_counter()
    model = costmodel.train(shifted_runs, robot=robot, cost=cost, epochs=epochs, **options)
    seconds = time.perf_counter() - began
    shifted = Shifted(model, baseline, level)
    # fc.gaps is called one run at a time so that Shifted knows the run it is scoring
    parts = []
    for run, truth in validation:
        shifted.run = run
        parts.append(fc.gaps(shifted, baseline, constant, [(run, truth)], cost))
    # pool the per-run squared errors back: recompute from per-run rmse and n
    n = np.array([p["n"] for p in parts], dtype=float)
    rmse = {key: float(np.sqrt(np.sum(n * np.array([p["rmse"][key] ** 2 for p in parts])) / n.sum()))
            for key in parts[0]["rmse"]}
    span = rmse["constant"] - rmse["floor"]
    training = model.card["training"]
    record = {"robot": robot, "cost": cost, "label": label, "runs": size, "val_runs": val,
              "architecture": model.card["architecture"]["id"], "options": options, "epochs": epochs,
              "epochs_run": training.get("epochs_run"), "best_epoch": training.get("best_epoch"),
              "alpha": training.get("fallback", {}).get("alpha"), "train_seconds": round(seconds, 1),
              "rmse": rmse, "n": int(n.sum()), "floor_gap": (rmse["model"] - rmse["floor"]) / span,
              "linear_gap": (rmse["linear"] - rmse["floor"]) / span}
    print(json.dumps(record), flush=True)
