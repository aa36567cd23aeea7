"""How much of the label's held-out ECE a calibration fitted on training terrain could remove, from
a run of the label's generalization rows (measure.py), for docs/results.md (issue 28, round 6):

    python docs/results/traversable/fold_levels.py RESULTS_DIR CACHE

For every outer fold, from the members' stored predictions of its held-out runs (each member as
trained: calibrated on its own validation terrains; nothing is trained): the fold's rate of
"not traversable", the members' mean P, and the ECE (10 bins) within the fold. Then, pooled over
the folds, two bounds that **look at the held-out labels** (diagnostics, never a choice): the ECE
with each fold's P shifted in the logit until its mean is the fold's rate (a calibration that knew
each new terrain's level), and the ECE of the one Platt map ``z → z / T + b`` fitted on the held-out
poses themselves (the best any single map of the classifier's family could do, wherever it was
fitted). Prints one JSON line."""
import json
import sys
from pathlib import Path

import numpy as np
from member_calibration import member_dirs
from scipy import optimize
from scipy.special import expit, logit

from costmodel.core.traversability import TRAVERSABLE
from costmodel.experiments.tasks import load_predictions
from costmodel.io.h5files import read_run
from costmodel.learn.classify import fit_calibration, probability
from costmodel.learn.metrics import ece


def at_rate(p: np.ndarray, rate: float) -> np.ndarray:
    """``p`` shifted in the logit until its mean is ``rate``."""
    z = logit(np.clip(p, 1e-6, 1 - 1e-6))
    return expit(z + optimize.brentq(lambda d: expit(z + d).mean() - rate, -20, 20))


if __name__ == "__main__":
    results, cache = json.loads((Path(sys.argv[1]) / "results.json").read_text()), Path(sys.argv[2])
    options = {c["name"]: c["options"] for cs in results["candidates"].values() for c in cs}
    folds, ps, ys = [], [], []
    for fold in results["folds"]:
        dirs = member_dirs(cache, fold["test_runs"], options[fold["chosen"]])
        predictions = [load_predictions(cache, dirs[seed].name) for seed in sorted(dirs)]
        spec = json.loads((dirs[0] / "spec.json").read_text())
        y_parts, p_parts = [], []
        for rel in spec["predict"]:
            y = read_run(cache / rel).cost(TRAVERSABLE)
            mean = np.stack([found[Path(rel).stem] for found in predictions]).astype(np.float64).mean(axis=0)
            keep = np.isfinite(y) & np.isfinite(mean)
            y_parts.append(y[keep])
            p_parts.append(mean[keep])
        y, p = np.concatenate(y_parts), np.concatenate(p_parts)
        folds.append({"fold": fold["fold"], "test_terrains": fold["test_terrains"], "poses": int(y.size),
                      "rate": round(float(y.mean()), 3), "mean_p": round(float(p.mean()), 3),
                      "ece": round(ece(p, y), 3)})
        ps.append(p)
        ys.append(y)
    y, p = np.concatenate(ys), np.concatenate(ps)
    z = np.log(np.arctanh(np.clip(p, 1e-9, 1 - 1e-7)))
    temperature, shift = fit_calibration(z, y)
    print(json.dumps({"folds": folds, "pooled_ece": round(ece(p, y), 4),
                      "ece_each_fold_at_its_rate": round(ece(np.concatenate([at_rate(q, r.mean()) for q, r in zip(ps, ys)]),
                                                             y), 4),
                      "ece_best_single_map_on_held_out": round(ece(probability(z / temperature + shift), y), 4),
                      "best_single_map": {"temperature": round(temperature, 3), "shift": round(shift, 3)}}))
