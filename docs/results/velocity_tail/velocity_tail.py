"""Why scarab2 velocity's path tail is bad, on bench/paths.py's reduced run (20 training runs, one
model, test terrains 1401-1403, 5 pairs each; its cached model: ``--cache`` of that run). One JSON
line per pair (the learned and geometric paths' regret and stuck flag; for a learned path through
stuck cells, what the model and the truth say on them), then per area the (heading bin, cell)s
where the simulator's ``stuck_mask`` (8 bins) says scarab2 makes no headway and the free ones,
with the learned model's costs there (its 16 bins at the mask's 8 headings), the geometric
model's and the vegetation height, and last the truth's and the model's costs on all of them.

    python docs/results/velocity_tail/velocity_tail.py BENCH_CACHE > velocity_tail.jsonl
"""
import json
import sys
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[3]))
import planner  # after the sys.path line above
from bench.pairs import bench_pairs, path_stuck
from bench.path_models import Settings, train_models
from bench.path_stats import OBJECTIVE
from bench.path_terrains import mapped, plan_pair
from costmodel.model.costmaps import planning_costmap
from costmodel.model.geometric import GeometricModel

SETTINGS = Settings(seeds=(1401, 1402, 1403), pairs=5, train_runs=20, members=1,
                    cases=(("scarab2", "velocity"),))


def spread(values: np.ndarray) -> dict:
    return {"n": int(values.size), "median": round(float(np.median(values)), 3),
            "p90": round(float(np.percentile(values, 90)), 3), "share_ge_3": round(float((values >= 3).mean()), 3)}


def pair_row(seed: int, start, goal, costs: dict, truth: np.ndarray, learned: np.ndarray, stuck: np.ndarray) -> dict:
    paths = plan_pair(costs, start, goal)
    best = planner.path_cost(truth, paths["oracle"], OBJECTIVE)
    row: dict = {"seed": seed, "start": [int(v) for v in start], "goal": [int(v) for v in goal]}
    for name in ("learned", "geometric"):
        row[name] = {"regret": round(planner.path_cost(truth, paths[name], OBJECTIVE) / best - 1.0, 4),
                     "stuck": path_stuck(stuck, paths[name])}
    cells = np.asarray(paths["learned"])
    anywhere = np.asarray(stuck.any(axis=0))
    hit = anywhere[cells[:, 0], cells[:, 1]]
    if hit.any():
        r, c = cells[hit, 0], cells[hit, 1]
        row["learned_stuck_cells"] = {"n": int(hit.sum()), "stuck_bins": stuck[:, r, c].sum(axis=0).tolist(),
                                      "model_max_over_bins": np.round(learned[:, r, c].max(axis=0), 2).tolist(),
                                      "truth_min_over_bins": np.round(truth[:, r, c].min(axis=0), 2).tolist()}
    return row


def main() -> None:
    from costmodel.sim import generate_terrain, stuck_mask, truth_fields

    model = train_models(SETTINGS, Path(sys.argv[1]), lambda t: print(t, file=sys.stderr))[("scarab2", "velocity")][0]
    areas: dict = {}
    overall: dict = {"stuck_truth": [], "stuck_model": [], "free_truth": [], "free_model": []}
    for seed in SETTINGS.seeds:
        terrain = generate_terrain(seed, size_m=SETTINGS.size_m)
        truth = truth_fields(terrain, "scarab2", methods=["velocity"], headings=8, draws=8)["velocity"].mean
        stuck = stuck_mask(terrain, "scarab2", 8)
        observed = mapped(terrain, "scarab2", seed)
        geometric = planning_costmap(GeometricModel("scarab2"), observed).mean
        learned = planning_costmap(model, observed).mean
        eligible = np.isfinite(geometric) & ~stuck.any(axis=0) & np.isfinite(learned.min(axis=0))
        costs = {"oracle": (truth, None, 0.0), "learned": (learned, None, 0.0), "geometric": (geometric, None, 0.0)}
        for start, goal in bench_pairs(eligible, terrain.map.resolution, SETTINGS, seed, "scarab2"):
            print(json.dumps(pair_row(seed, start, goal, costs, truth, learned, stuck)), flush=True)
        at_mask = learned[:: learned.shape[0] // stuck.shape[0]]
        scored = np.isfinite(at_mask)
        shape = stuck.shape
        for label, mask in (("stuck", stuck), ("free", ~stuck)):
            overall[f"{label}_truth"].append(truth[mask & scored])
            overall[f"{label}_model"].append(at_mask[mask & scored])
            for a in np.unique(terrain.area_id):
                sel = mask & scored & (np.broadcast_to(terrain.area_id, shape) == a)
                entry = areas.setdefault((terrain.area_names[a], label), {"learned": [], "geometric": [], "veg": []})
                entry["learned"].append(at_mask[sel])
                entry["geometric"].append(np.broadcast_to(geometric, shape)[sel])
                entry["veg"].append(np.broadcast_to(terrain.vegetation, shape)[sel])
    for (name, label), entry in sorted(areas.items()):
        learned_values = np.concatenate(entry["learned"])
        if learned_values.size:
            print(json.dumps({"area": name, "cells": label, "learned": spread(learned_values),
                              "geometric": spread(np.concatenate(entry["geometric"])),
                              "vegetation_median_m": round(float(np.median(np.concatenate(entry["veg"]))), 3)}))
    print(json.dumps({key: spread(np.concatenate(parts)) for key, parts in overall.items()}))


if __name__ == "__main__":
    main()
