"""Which label rule makes the chance constraint protect? On bench/paths.py's training terrain only
(issue 28, round 8):

    python docs/results/traversable/label_paths.py ROBOT SHARE:T[,SHARE:T...]

For each rule (d = SHARE · v_cmd · T within T s) the bench's 20 training runs are relabelled by it
and ``bench.p_max_choice.cross_fitted_counts`` (``choose_p_max``'s) runs on them as bench/paths.py does (cross-fitted
classifiers, each scoring the terrain seeds its runs leave out — round 8: two halves; since
round 10: ``bench.p_max_choice.FOLDS`` folds — observed as the bench observes its terrains, 10
pairs each by the bench's rule): per p_max of
``bench.stuck_paths.P_MAX_GRID`` the pairs refused, refused wrongly (a stuck-free path connects
them) and stuck, and the p_max the rule picks with its failures (``bench.p_max_choice.pick``);
and the cross-fitted classifiers' P over every cell and heading bin of those terrains against
``stuck_mask`` (AUC). Prints one JSON line per rule. Never a test terrain; nothing is cached."""
import json
import sys
import time
from dataclasses import replace

import numpy as np

from bench.path_models import Settings, train_terrain_seeds, training_runs
from bench.p_max_choice import cross_fitted_counts, pick
from bench.paths import mapped
from bench.stuck_paths import P_MAX_GRID, p_stuck_layer
from costmodel.core.traversability import TRAVERSABLE, LabelRule, traversable_labels
from costmodel.learn.metrics import auc
from costmodel.sim import generate_terrain, stuck_mask


def relabelled(runs: list, rule: LabelRule) -> list:
    """``runs`` with their traversable label recomputed by ``rule``."""
    return [replace(run, costs={**run.costs, TRAVERSABLE: traversable_labels(run.trajectory, rule)}) for run in runs]


def rule_figures(runs: list, seeds: list[int], robot: str, settings: Settings) -> dict:
    """The cross-fitted counts per p_max and the P-vs-``stuck_mask`` AUC of ``runs`` (labelled)."""
    p_all, truth_all = [], []

    def score_p(classifier, seed: int) -> None:
        terrain = generate_terrain(seed, size_m=settings.size_m)
        p = p_stuck_layer(classifier, mapped(terrain, robot, seed))
        keep = np.isfinite(p)
        p_all.append(p[keep])
        truth_all.append(stuck_mask(terrain, robot, p.shape[0])[keep].astype(np.float64))

    totals = cross_fitted_counts(settings, robot, runs, seeds, mapped, score_p)
    chosen = pick(totals)
    return {"p_max": chosen, "failed": totals[chosen]["wrong_refusals"] + totals[chosen]["stuck"],
            "auc_vs_stuck_mask": auc(np.concatenate(p_all), np.concatenate(truth_all)),
            "counts": {str(p): totals[p] for p in P_MAX_GRID}}


if __name__ == "__main__":
    robot, settings = sys.argv[1], Settings()
    runs, seeds = training_runs(robot, settings), train_terrain_seeds(settings)
    for text in sys.argv[2].split(","):
        began = time.perf_counter()
        share, horizon = (float(part) for part in text.split(":"))
        labelled = relabelled(runs, LabelRule(horizon, None, share))
        rate = float(np.nanmean(np.concatenate([run.cost(TRAVERSABLE) for run in labelled])))
        print(json.dumps({"robot": robot, "share": share, "horizon_s": horizon, "label_rate": rate,
                          **rule_figures(labelled, seeds, robot, settings),
                          "seconds": round(time.perf_counter() - began, 1)}), flush=True)
