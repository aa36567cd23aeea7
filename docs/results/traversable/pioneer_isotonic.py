"""Would an isotonic map over the pooled members calibrate the Pioneer's held-out terrain better
than the pooled Platt map? (issue 28, round 8; the choice each fold could make on its training
terrain only)

    python docs/results/traversable/pioneer_isotonic.py RESULTS_DIR CACHE

For each outer fold of RESULTS_DIR (a ``measure.py`` run) its members (found in CACHE as
member_calibration.py finds them): their uncalibrated scores z at their own validation poses
(``pooled_calibration.out_of_fold``, the pooled fit's data) and at the fold's held-out poses.
Maps fitted on the pooled validation poses only: the pooled Platt map (``pooled_fit``) and an
isotonic map of z (``scipy.optimize.isotonic_regression``, read between its steps by linear
interpolation), each applied to every member and the members' P averaged. Then, on the members'
validation terrain only, the leave-one-terrain-out comparison of the two
(``pooled_calibration.cross_validated``'s protocol: the lower Brier score is the one a fold
would choose). Held-out AUC, Brier score and ECE of each map pooled over the folds. Prints one
JSON line; nothing is trained."""
import json
import sys
from pathlib import Path

import numpy as np
from scipy.optimize import isotonic_regression

from costmodel.experiments.generalization_classify import member_val_runs
from costmodel.learn.metrics import classification_scores
from costmodel.learn.pooled_calibration import OutOfFold, out_of_fold, pooled_fit
from costmodel.learn.classify import probability
from member_calibration import fold_members


def isotonic_map(z: np.ndarray, y: np.ndarray):
    """The isotonic (non-decreasing) fit of ``y`` on ``z``, as a function of new scores."""
    order = np.argsort(z, kind="stable")
    fitted = isotonic_regression(y[order]).x
    return lambda new: np.interp(new, z[order], fitted)


def platt_map(z: np.ndarray, y: np.ndarray):
    """The Platt map ``z → z / T + b`` fitted on ``z``, ``y`` (``pooled_fit``), as a function of new scores."""
    temperature, shift = pooled_fit([OutOfFold(z, y, np.zeros(z.size))])
    return lambda new: probability(new / temperature + shift)


MAPS = {"platt": platt_map, "isotonic": isotonic_map}


def loto(parts: list[OutOfFold]) -> dict:
    """Brier score of each map on the members' validation terrains, each left out in turn."""
    scores: dict[str, list] = {name: [] for name in MAPS}
    ys = []
    for held in sorted({t for part in parts for t in part.terrain.tolist()}):
        z = np.concatenate([part.z[part.terrain != held] for part in parts])
        y = np.concatenate([part.y[part.terrain != held] for part in parts])
        if np.unique(y).size < 2:
            continue
        for part in parts:
            at = part.terrain == held
            for name, fit in MAPS.items():
                scores[name].append(fit(z, y)(part.z[at]))
            ys.append(part.y[at])
    y = np.concatenate(ys)
    return {name: float(np.mean((np.concatenate(p) - y) ** 2)) for name, p in scores.items()}


if __name__ == "__main__":
    results, cache = json.loads((Path(sys.argv[1]) / "results.json").read_text()), Path(sys.argv[2])
    held: dict[str, list] = {**{name: [] for name in MAPS}, "chosen_by_loto": [], "y": []}
    folds = []
    for fold, dirs, runs, models, test_runs in fold_members(results, cache):
        parts = [out_of_fold(model, member_val_runs(cache, dirs[seed].name, runs)) for model, seed in zip(models, sorted(dirs))]
        tests = [out_of_fold(model, test_runs) for model in models]
        z = np.concatenate([part.z for part in parts])
        y = np.concatenate([part.y for part in parts])
        p = {name: np.mean([fit(z, y)(test.z) for test in tests], axis=0) for name, fit in MAPS.items()}
        brier = loto(parts)
        chosen = min(MAPS, key=lambda name: (brier[name], name != "platt"))
        for name in MAPS:
            held[name].append(p[name])
        held["chosen_by_loto"].append(p[chosen])
        held["y"].append(tests[0].y)
        folds.append({"fold": fold["fold"], "loto_brier": brier, "chosen": chosen,
                      **{name: classification_scores(p[name], tests[0].y) for name in MAPS}})
    y = np.concatenate(held.pop("y"))
    print(json.dumps({"folds": folds, **{name: classification_scores(np.concatenate(v), y) for name, v in held.items()}}))
