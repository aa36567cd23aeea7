"""The traversable label's rows of the generalization protocol at reduced sizes, for docs/results.md:

    python docs/results/traversable/measure.py EPOCHS OUT DATASETS RUNS_PER_MAP [CACHE [SCARAB_RUNS [MEMBERS]]]

DATASETS: a comma-separated subset of pioneer, scarab2, spot; RUNS_PER_MAP: the Pioneer runs per
heightmap; SCARAB_RUNS: Scarab II's simulated runs (default 16, two per terrain; round 3: 32);
MEMBERS: each outer fold's ensemble (default 2).

Every data set chooses among its candidates by inner cross-validation on the outer fold's
training terrains only. Round 3 adds to each robot's windows the **heading-aware classifier**
(``terrex-fourier-v1``, the robot's heading design, each pose at its own yaw: its P per
heading; JSON name ``fourier-cells``). The windows are round 2's: the Pioneer map-frame,
robot-frame 16 cells 5 ahead and 2 ahead (0.15 m: the label's look-ahead is 0.10 m of a
commanded 0.225 m); Scarab II robot-frame 2 or 4 cells ahead (0.15 m, the middle of the label's
0.3 m look-ahead, or 0.3 m, where the robot is commanded to be after T); Spot robot-frame 0 or 5
cells ahead (0.375 m, the middle of its 0.75 m look-ahead). Every candidate with one sample per
visited cell and heading bin. Spot's terrains each hold a boulder field besides their two drawn
areas (``PoolSpec.extra_areas``, the opt-in ``boulders`` area of costmodel/sim/areas.py): on the
default areas Spot is never stuck (``stuck_mask`` is empty), so its target could not be measured.
Round 6 (``pioneer6``, ``pioneer6b``): the heading-aware classifier alone, then against a readout
reach of 5 cells; every label row also scores one calibration pooled over the members
(costmodel/learn/pooled_calibration.py) beside each member's own. Round 7 (``scarab2-7``):
Scarab II on bench/paths.py's terrain family (every area on each 20 m terrain, 90 s runs);
(``pioneer7``): the validation terrains drawn at random or matched on their rate
(``val_split``), chosen by the inner cross-validation."""
import json
import sys

from costmodel.core.traversability import TRAVERSABLE
from costmodel.experiments.generalization import (FOURIER, PIONEER, PIONEER_CANDIDATES, SCARAB_CANDIDATES,
                                                  SPOT_CANDIDATES, Candidate, Dataset, Sizes, first_pioneer_runs)
from costmodel.experiments.generalization_run import run_generalization
from costmodel.experiments.pools import PoolSpec
from costmodel.sim import AREA_NAMES


def ahead(candidate: Candidate, cells_ahead: int) -> Candidate:
    """A robot-frame candidate with its window centred ``cells_ahead`` cells ahead instead."""
    return Candidate(f"robot-ahead{cells_ahead}", {**candidate.options, "window_ahead": cells_ahead})


def calibrated(candidate: Candidate, **options: object) -> Candidate:
    """``candidate`` with the classifier options ``options`` (round 4: calibration on the
    validation poses, temperature alone, a positive-class weight), named after them."""
    suffix = {"calibrate_on": "", "calibration": "", "positive_weight": "w", "val_fraction": "val", "val_split": ""}
    name = "-".join([candidate.name, *(f"{suffix[k]}{v}" for k, v in options.items())])
    return Candidate(name, {**candidate.options, **options})


def reach(candidate: Candidate, cells: int) -> Candidate:
    """The heading-aware ``candidate`` with readout circles out to ``cells`` cells, its window the
    Pioneer's footprint window (8 cells) widened by the reach on every side."""
    return Candidate(f"{candidate.name}-reach{cells}",
                     {**candidate.options, "architecture": {"reach": cells}, "window": 8 + 2 * cells})


def cells(*candidates: Candidate) -> tuple[Candidate, ...]:
    return tuple(Candidate(c.name + "-cells", {**c.options, "average_cells": True}) for c in candidates)


if __name__ == "__main__":
    epochs, out, which = int(sys.argv[1]), sys.argv[2], sys.argv[3].split(",")
    scarab_runs = int(sys.argv[6]) if len(sys.argv) > 6 else 16
    datasets = {
        "pioneer": Dataset(PIONEER, "pioneer3at", (TRAVERSABLE,), None, 6,
                           candidates=cells(*PIONEER_CANDIDATES[:2], ahead(PIONEER_CANDIDATES[1], 2), FOURIER)),
        # round 4: the heading-aware classifier alone, its calibration and loss chosen by the inner CV
        "pioneer4": Dataset(PIONEER, "pioneer3at", (TRAVERSABLE,), None, 6,
                            candidates=cells(FOURIER, calibrated(FOURIER, calibrate_on="poses"),
                                             calibrated(FOURIER, calibrate_on="poses", calibration="temperature"),
                                             calibrated(FOURIER, calibrate_on="poses", positive_weight=2.0))),
        # round 4, second run: the calibration on twice the validation terrain (4 of 9 held out, not 2)
        "pioneer4b": Dataset(PIONEER, "pioneer3at", (TRAVERSABLE,), None, 6,
                             candidates=cells(FOURIER, calibrated(FOURIER, val_fraction=0.4))),
        # round 6: round 3's recipe alone (no inner trainings); the label rows choose per fold between
        # each member's own calibration and one pooled over the members (costmodel/learn/pooled_calibration.py)
        "pioneer6": Dataset(PIONEER, "pioneer3at", (TRAVERSABLE,), None, 6, candidates=cells(FOURIER)),
        # round 6, second run: against a reach of 5 cells (0.375 m: the readout circles look further
        # along the heading than the 0.225 m a commanded 1.5 s covers), by the inner cross-validation
        # round 7: round 6's recipe against the validation terrains matched on their not-traversable
        # rate (val_split "matched"), by the inner cross-validation; run with MEMBERS 3
        "pioneer7": Dataset(PIONEER, "pioneer3at", (TRAVERSABLE,), None, 6,
                            candidates=cells(FOURIER, calibrated(FOURIER, val_split="matched"))),
        "pioneer6b": Dataset(PIONEER, "pioneer3at", (TRAVERSABLE,), None, 6,
                             candidates=cells(FOURIER, reach(FOURIER, 5))),
        # round 4: round 3's most chosen window (4 cells ahead), its calibration and loss chosen by the inner CV
        "scarab2-4": Dataset("scarab2", "scarab2", (TRAVERSABLE,),
                             PoolSpec("scarab2", seed=11, runs=scarab_runs, duration_s=40.0, size_m=12.0,
                                      runs_per_terrain=2), 4,
                             ("elevation", "a", "b"),
                             candidates=cells(*(calibrated(ahead(SCARAB_CANDIDATES[1], 4), **options) for options in (
                                 {}, {"calibrate_on": "poses"}, {"calibrate_on": "poses", "positive_weight": 2.0})))),
        # round 7: the terrain family of bench/paths.py's training runs (every area on each 20 m
        # terrain, 90 s runs, one run per terrain), SCARAB_RUNS of them; the window ahead, the
        # positive-class weight and the heading-aware network chosen by the inner CV
        "scarab2-7": Dataset("scarab2", "scarab2", (TRAVERSABLE,),
                             PoolSpec("scarab2", seed=17, runs=scarab_runs, areas_per_run=len(AREA_NAMES)), 4,
                             ("elevation", "a", "b"),
                             candidates=cells(ahead(SCARAB_CANDIDATES[1], 4),
                                              calibrated(ahead(SCARAB_CANDIDATES[1], 4), positive_weight=2.0),
                                              FOURIER)),
        "scarab2": Dataset("scarab2", "scarab2", (TRAVERSABLE,),
                           PoolSpec("scarab2", seed=11, runs=scarab_runs, duration_s=40.0, size_m=12.0,
                                    runs_per_terrain=2), 4,
                           ("elevation", "a", "b"),
                           candidates=cells(SCARAB_CANDIDATES[1], ahead(SCARAB_CANDIDATES[1], 4), FOURIER)),
        "spot": Dataset("spot", "spot", (TRAVERSABLE,),
                        PoolSpec("spot", seed=12, runs=16, duration_s=40.0, size_m=12.0, runs_per_terrain=2,
                                 extra_areas=("boulders",)), 4,
                        candidates=cells(SPOT_CANDIDATES[1], ahead(SPOT_CANDIDATES[1], 5), FOURIER)),
    }
    members = int(sys.argv[7]) if len(sys.argv) > 7 else 2
    size = Sizes(datasets=tuple(datasets[name] for name in which), inner_folds=2, members=members, epochs=epochs, patience=6,
                 pioneer_runs=first_pioneer_runs(int(sys.argv[4])))
    line = run_generalization(out, workers=2, cache=sys.argv[5] if len(sys.argv) > 5 else None,
                              pioneer_data="../shared/data/chavez2018", size=size, show_progress=True)
    print(json.dumps(line))
