"""Does the chance constraint avoid the stuck cells the unconstrained learned plan crosses? On
bench/paths.py's test terrains, with the bench's own trained models (its cache's folders), for
docs/results.md (issue 28, paths):

    python docs/results/traversable/stuck_p.py CLASSIFIER_DIR COST_MODEL_DIR PAIRS [SEEDS]

For Scarab II on each test terrain (SEEDS: comma-separated, default the bench's six): the
classifier's P(not traversable) on the observed map (``bench.stuck_paths.p_stuck_layer``) at the
simulator's stuck (heading bin, cell)s (``stuck_mask``, 8 bins) against the other scored ones
(quantiles, the share above each p_max of ``bench.stuck_paths.P_MAX_GRID``, AUC); then PAIRS
pairs per terrain by the bench's rule, each planned on the cost model's costmap unconstrained
and under every p_max of the grid: how many paths cross a stuck cell, how many are refused, how
many differ from the unconstrained path, and
on the unconstrained paths that get stuck the largest P their stuck steps read. Prints one JSON
line. Nothing is trained: the models are the ones the bench planned with."""
import json
import sys
from dataclasses import replace

import numpy as np

import costmodel
import planner
from bench.pairs import bench_pairs, path_stuck
from bench.path_models import DEFAULT_SEEDS, Settings
from bench.path_stats import OBJECTIVE
from bench.paths import mapped
from bench.stuck_paths import P_MAX_GRID, p_stuck_layer, plan_constrained
from costmodel.learn.metrics import auc
from costmodel.model.costmaps import planning_costmap
from costmodel.sim import generate_terrain, stuck_mask
from planner.headings import move_bins, move_index

ROBOT = "scarab2"


def stuck_step_p(p: np.ndarray, stuck: np.ndarray, cells: np.ndarray) -> float:
    """The largest P over the (bin, cell)s where the path's steps cross a stuck one (``path_stuck``'s reading)."""
    steps = np.diff(cells, axis=0)
    bins_a, bins_b = move_bins(stuck.shape[0])
    move = move_index(steps[:, 0], steps[:, 1])
    found = []
    for bins in (bins_a[move], bins_b[move]):
        for ends in (cells[1:], cells[:-1]):
            hit = stuck[bins, ends[:, 0], ends[:, 1]]
            found.extend(p[bins[hit], ends[hit, 0], ends[hit, 1]].tolist())
    return float(max(found))


if __name__ == "__main__":
    classifier, cost_model = costmodel.load_model(sys.argv[1]), costmodel.load_model(sys.argv[2])
    seeds = tuple(int(s) for s in sys.argv[4].split(",")) if len(sys.argv) > 4 else DEFAULT_SEEDS
    settings = replace(Settings(), seeds=seeds, pairs=int(sys.argv[3]))
    at_stuck, elsewhere = [], []
    counts = {"pairs": 0, "learned_stuck": 0, "learned_stuck_p": [],
              **{str(p): {"stuck": 0, "refused": 0, "changed": 0, "avoided_learned_stuck": 0} for p in P_MAX_GRID}}
    for seed in settings.seeds:
        terrain = generate_terrain(seed, size_m=settings.size_m)
        stuck = stuck_mask(terrain, ROBOT, settings.truth_headings)
        observed = mapped(terrain, ROBOT, seed)
        planned_p = p_stuck_layer(classifier, observed)
        # the truth's 8 bins: a heading-free layer in each; of 16 bins the even ones, centred on the 8's
        p = (np.broadcast_to(planned_p, stuck.shape) if planned_p.ndim == 2
             else planned_p[::planned_p.shape[0] // stuck.shape[0]])
        costs = planning_costmap(cost_model, observed).mean
        scored = np.isfinite(p)
        at_stuck.append(p[scored & stuck])
        elsewhere.append(p[scored & ~stuck])
        eligible = np.isfinite(p.min(axis=0)) & np.isfinite(costs if costs.ndim == 2 else costs.min(axis=0))
        eligible &= ~stuck.any(axis=0)
        for start, goal in bench_pairs(eligible, terrain.map.resolution, settings, seed, ROBOT):
            counts["pairs"] += 1
            learned = planner.plan(costs, start, goal, objective=OBJECTIVE).cells
            learned_stuck = path_stuck(stuck, learned)
            if learned_stuck:
                counts["learned_stuck"] += 1
                counts["learned_stuck_p"].append(round(stuck_step_p(p, stuck, learned), 3))
            for p_max in P_MAX_GRID:
                cells = plan_constrained(costs, planned_p, start, goal, OBJECTIVE, p_max)
                entry = counts[str(p_max)]
                if cells is None:
                    entry["refused"] += 1
                    continue
                entry["changed"] += int(not np.array_equal(cells, learned))
                if path_stuck(stuck, cells):
                    entry["stuck"] += 1
                elif learned_stuck:
                    entry["avoided_learned_stuck"] += 1
    stuck_p, other_p = np.concatenate(at_stuck), np.concatenate(elsewhere)
    quantiles = (0.1, 0.25, 0.5, 0.75, 0.9)
    print(json.dumps({
        "seeds": list(settings.seeds), "stuck_bins_cells": int(stuck_p.size), "other_bins_cells": int(other_p.size),
        "p_at_stuck_quantiles": dict(zip(map(str, quantiles), np.quantile(stuck_p, quantiles).round(3).tolist())),
        "p_elsewhere_quantiles": dict(zip(map(str, quantiles), np.quantile(other_p, quantiles).round(3).tolist())),
        "share_above": {str(t): [round(float((stuck_p > t).mean()), 4), round(float((other_p > t).mean()), 4)]
                        for t in P_MAX_GRID},
        "auc_vs_stuck_mask": auc(np.concatenate([stuck_p, other_p]),
                                 np.concatenate([np.ones(stuck_p.size), np.zeros(other_p.size)])),
        **counts}))
