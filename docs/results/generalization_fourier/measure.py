"""The generalization protocol's regression rows at reduced sizes (issue 23): with the heading-aware
candidate (the protocol's candidates: map frame, robot frame, ``terrex-fourier-v1``), without it
(the protocol before it: map and robot frame), and the heading-aware network alone (no inner
choice), on the same pools and outer folds, one cache (shared trainings run once).

    python docs/results/generalization_fourier/measure.py DATASET MODE OUT CACHE [PIONEER_RUNS_PER_AREA]

DATASET: scarab2, spot or pioneer; MODE: fourier (with it), today (without it), only (it alone),
map (the map-frame terrex-cnn-v1 alone); round 9: protocol (the protocol's candidates now: Spot's
with its default terrex-residual-v1), default (the robot's default architecture for the cost
alone, no inner choice), with-default (map, robot frame and the default: the protocol's list less
the heading-aware candidate where the default is another).
Sizes: Scarab II and Spot 32 runs of 40 s on 16 terrains of 12 m (pool seeds 11 and 12, 2 runs a
terrain), 4 outer folds; the Pioneer the first 4 runs of each of the 11 heightmaps, 3 outer
folds; 2 inner folds, 1 member, at most 60 epochs, patience 8.
"""
import json
import sys

from costmodel.experiments.generalization import (FOURIER, PIONEER, PIONEER_CANDIDATES, RESIDUAL, SCARAB_CANDIDATES,
                                                  SPOT_CANDIDATES, Dataset, Sizes, first_pioneer_runs)
from costmodel.experiments.generalization_run import run_generalization
from costmodel.experiments.pools import PoolSpec


def candidates(full, mode, default):
    """fourier: map, robot frame and the heading-aware candidate; today: without the heading-aware
    one; only: it alone; map: the map-frame terrex-cnn-v1 alone; protocol: the protocol's list;
    default: ``default`` alone; with-default: map, robot frame and ``default``"""
    return {"fourier": full[:2] + (FOURIER,), "today": full[:2], "only": (FOURIER,), "map": full[:1],
            "protocol": full, "default": (default,), "with-default": full[:2] + (default,)}[mode]


if __name__ == "__main__":
    name, mode, out, cache = sys.argv[1:5]
    runs_per_area = int(sys.argv[5]) if len(sys.argv) > 5 else 4
    datasets = {
        "scarab2": Dataset("scarab2", "scarab2", ("velocity", "slope"),
                           PoolSpec("scarab2", seed=11, runs=32, duration_s=40.0, size_m=12.0, runs_per_terrain=2), 4,
                           ("elevation", "a", "b"), candidates=candidates(SCARAB_CANDIDATES, mode, FOURIER)),
        "spot": Dataset("spot", "spot", ("angle",),
                        PoolSpec("spot", seed=12, runs=32, duration_s=40.0, size_m=12.0, runs_per_terrain=2), 4,
                        candidates=candidates(SPOT_CANDIDATES, mode, RESIDUAL)),
        "pioneer": Dataset(PIONEER, "pioneer3at", ("velocity", "difference"), None, 3,
                           candidates=candidates(PIONEER_CANDIDATES, mode, PIONEER_CANDIDATES[0])),
    }
    size = Sizes(datasets=(datasets[name],), inner_folds=2, members=1, epochs=60, patience=8,
                 pioneer_runs=first_pioneer_runs(runs_per_area))
    line = run_generalization(out, workers=2, cache=cache, pioneer_data="../shared/data/chavez2018", size=size,
                              show_progress=True)
    print(json.dumps(line))
