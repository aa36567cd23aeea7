"""Round 14: does the derived relief layer carry what scarab2's velocity cost needs? Per
validation terrain 0-7 of bench/floor_curve.py's cache (bench/paths.py's training family): at
each pose's leading-legs cell (``TerrainResponse.front_cells``) the layer ``elevation.relief``
made from the run's *observed* elevation against the simulator's relief of the true ground, and
each against the truth (``pose_truth``); poses whose truth is at least 5 ("dear") their means.
One JSON line per terrain.

    python docs/results/floor_curve/relief_seen.py CACHE    # a bench/floor_curve.py --cache DIR
"""

from __future__ import annotations

import json
import sys
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[3]))

from bench.floor_curve import cached_run, training_terrain
from costmodel.model.derived import RELIEF_RADIUS_M, relief_layer
from costmodel.sim.bodies import get_body
from costmodel.sim.physics import relief_m, terrain_response

ROBOT, COST, TERRAINS, DEAR = "scarab2", "velocity", range(8), 5.0


def correlation(a: np.ndarray, b: np.ndarray) -> float | None:
    return float(np.corrcoef(a, b)[0, 1]) if a.size > 2 else None


def main() -> None:
    cache = Path(sys.argv[1])
    for index in TERRAINS:
        run, truth = cached_run(ROBOT, index, cache, truth_of=COST)
        terrain = training_terrain(index)
        cost = truth[COST]
        trajectory = run.trajectory
        x, y, yaw = (np.asarray(value, dtype=np.float64) for value in (trajectory.x, trajectory.y, trajectory.yaw))
        rows, cols = terrain_response(terrain, get_body(ROBOT)).front_cells(x, y, yaw)
        true = relief_m(terrain.ground, terrain.map.resolution, RELIEF_RADIUS_M)[rows, cols]
        seen = relief_layer(run.map.layer("elevation"), run.map.resolution)[rows, cols]
        known = np.isfinite(seen) & np.isfinite(cost)
        dear = known & (cost >= DEAR)
        print(json.dumps({
            "terrain": index, "areas": run.area, "poses": int(known.sum()), "dear": int(dear.sum()),
            "corr_seen_true_relief": correlation(seen[known], true[known]),
            "corr_truth_seen_relief": correlation(cost[known], seen[known]),
            "corr_truth_true_relief": correlation(cost[known], true[known]),
            "mean_seen_minus_true_m": float((seen[known] - true[known]).mean()),
            "dear_mean_seen_true_m": [float(seen[dear].mean()), float(true[dear].mean())] if dear.any() else None}))


if __name__ == "__main__":
    main()
