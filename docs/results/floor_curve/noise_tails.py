"""Issue 23 round 10 (brief item 3): is the measured cost's noise heavy-tailed? On
bench/floor_curve.py's validation terrains (its training family, runs 0-7: both folds), the
noise is the measured cost minus the truth at the pose's own yaw (its expectation,
``costmodel.sim.truth.pose_truth``, 16 draws), on the scored poses.

    python docs/results/floor_curve/noise_tails.py CACHE ROBOT:COST[,ROBOT:COST...]

One JSON line per case: the noise's SD, excess kurtosis (0 for a normal), the share of poses
beyond 3 SD (0.27 % for a normal) and the share of the squared noise they carry.
"""
import json
import sys
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[3]))   # the repository root
from bench import floor_curve as fc
from costmodel.sim.truth import scored_poses

cache = Path(sys.argv[1])
for case in sys.argv[2].split(","):
    robot, cost = case.split(":")
    parts, measured_all = [], []
    for index in range(8):
        run, truth = fc.cached_run(robot, index, cache, truth_of=cost)
        keep = scored_poses(run, cost, fc.SCORED_WINDOW)
        parts.append(run.cost(cost)[keep] - truth[cost][keep])
        measured_all.append(run.cost(cost)[keep])
    noise, measured = np.concatenate(parts), np.concatenate(measured_all)
    sd = float(noise.std())
    tail = np.abs(noise - noise.mean()) > 3 * sd
    print(json.dumps({"robot": robot, "cost": cost, "poses": int(noise.size), "noise_sd": round(sd, 4),
                      "excess_kurtosis": round(float(np.mean((noise - noise.mean()) ** 4) / sd ** 4 - 3), 2),
                      "beyond_3sd": round(float(tail.mean()), 4),
                      "squared_noise_beyond_3sd": round(float(np.sum(noise[tail] ** 2) / np.sum(noise ** 2)), 3),
                      "noise_quantiles_1_50_99": [round(float(q), 3) for q in np.quantile(noise, [0.01, 0.5, 0.99])],
                      "measured_ge_9": round(float(np.mean(measured >= 9)), 4)}), flush=True)
