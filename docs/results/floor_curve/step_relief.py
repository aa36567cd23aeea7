"""Round 12: scarab2 velocity on the terrains with steps of bench/floor_curve.py's fold 1 (training
runs 8-71, validation terrain 5), each run's poses on a riser — an 8-cell (0.6 m) window's
elevation range 0.10-0.20 m — with that range's median and their mean measured cost (for
validation terrain 5 also the truth's), to see whether the step's height tells a costly flight
from a cheap one.

    python docs/results/floor_curve/step_relief.py CACHE    # bench/floor_curve.py --cache DIR of --val-start 4
"""

from __future__ import annotations

import json
import sys
from pathlib import Path

import numpy as np
from scipy.ndimage import maximum_filter, minimum_filter

from costmodel import read_run
from costmodel.io.npyfile import read_stored_npy

WINDOW = 8                  # scarab2's footprint window, cells
RISER = (0.10, 0.20)        # m: the window's elevation range on a riser


def relief(run) -> np.ndarray:
    """The elevation range (m) of the WINDOW-cell square around each pose's cell."""
    elevation = run.map.layer("elevation")
    elevation = np.where(np.isfinite(elevation), elevation, np.nanmean(elevation))
    span = maximum_filter(elevation, WINDOW) - minimum_filter(elevation, WINDOW)
    rows, cols = run.pose_cells()
    return span[rows, cols]


def main() -> None:
    cache = Path(sys.argv[1])
    for index in [5, *range(8, 72)]:
        run = read_run(cache / f"scarab2-{index}.h5")
        if "steps" not in run.area.split(","):
            continue
        cost = run.cost("velocity")
        span = relief(run)
        riser = np.isfinite(cost) & (cost > 0) & (span >= RISER[0]) & (span < RISER[1])
        record = {"terrain": index, "role": "validation" if index == 5 else "train", "areas": run.area,
                  "riser_poses": int(riser.sum()),
                  "relief_median_m": float(np.median(span[riser])) if riser.any() else None,
                  "mean_cost": float(cost[riser].mean()) if riser.any() else None,
                  "share_cost_5_or_more": float((cost[riser] >= 5).mean()) if riser.any() else None}
        if index == 5:
            truth = read_stored_npy(cache / f"scarab2-{index}-velocity.npy", (len(run.trajectory),))
            record["mean_truth"] = float(truth[riser].mean())
        print(json.dumps(record))


if __name__ == "__main__":
    main()
