"""Why the label rows' costmaps rank ``stuck_mask`` so much worse on each held-out run's own map
than on a surveyed one (issue 28, round 8): sensor noise or unknown cells?

    python docs/results/traversable/own_map.py RESULTS_DIR CACHE

For each outer fold of RESULTS_DIR (a Scarab II run of ``measure.py``) the fold's members (found
in CACHE as member_calibration.py finds them, with the calibration the fold chose) score every
held-out terrain on three maps: the run's own sensed map (``run.map``, the protocol's
``vs_stuck_mask``), the same terrain without sensor noise (the simulator's true top and colour
layers) and the surveyed map (``bench.paths.mapped``). On the own map the AUC against
``stuck_mask`` is also given per band of the cell's distance to the nearest cell the run
visited — the simulator's depth noise grows with it (0.005 m + 0.002 m/m² · range², at most
0.03 m; ``costmodel.sim.sensors``) — with the share of unknown (NaN) cells and of cells P
leaves unscored. Prints one JSON line per fold and one pooled; nothing is trained."""
import json
import sys
from pathlib import Path

import numpy as np
from scipy import ndimage

from bench.paths import mapped
from costmodel.core.terrain_map import TerrainMap
from costmodel.core.traversability import TRAVERSABLE
from costmodel.learn.metrics import auc
from costmodel.model.costmaps import score
from costmodel.sim import stuck_mask
from survey_auc import fold_variants, terrain_of_run

BANDS_M = (0.0, 0.5, 1.0, 2.0, 3.5, np.inf)   # 3.5 m: where the depth noise reaches its 0.03 m cap
MAPS = ("own", "noise_free", "surveyed")


def true_map(terrain, channels) -> TerrainMap:
    """The terrain as a noise-free sensor would map it: its true top and colour layers."""
    layers = {c: (terrain.top if c == "elevation" else terrain.map.layer(c)).astype(np.float32) for c in channels}
    return TerrainMap(layers, resolution=terrain.map.resolution, origin_x=terrain.map.origin_x,
                      origin_y=terrain.map.origin_y, frame=terrain.map.frame)


def range_from_path(run) -> np.ndarray:
    """Each cell's distance (m) to the nearest cell under a pose of ``run``."""
    rows, cols = run.pose_cells()
    unvisited = np.ones(run.map.shape, dtype=bool)
    inside = (rows >= 0) & (rows < run.map.shape[0]) & (cols >= 0) & (cols < run.map.shape[1])
    unvisited[rows[inside], cols[inside]] = False
    return ndimage.distance_transform_edt(unvisited) * run.map.resolution


def summary(found: dict) -> dict:
    """AUC against ``stuck_mask`` on each map, and on the own map per band of range from the path."""
    truth = np.concatenate(found["truth_own"])
    out = {"cells_bins": int(truth.size), "stuck_share": round(float(truth.mean()), 4),
           "unknown_share_own": round(float(np.mean(found["unknown"])), 4)}
    for name in MAPS:
        out[f"auc_{name}"] = round(float(auc(np.concatenate(found[name]), np.concatenate(found[f"truth_{name}"]))), 4)
    p, rng = np.concatenate(found["own"]), np.concatenate(found["range"])
    for low, high in zip(BANDS_M[:-1], BANDS_M[1:]):
        at = (rng >= low) & (rng < high)
        value = auc(p[at], truth[at]) if at.any() else None
        out[f"band_{low:g}_{high:g}"] = {"share": round(float(at.mean()), 4), "stuck_share": round(float(truth[at].mean()), 4) if at.any() else None,
                                         "auc": None if value is None else round(float(value), 4)}
    return out


if __name__ == "__main__":
    results, cache = json.loads((Path(sys.argv[1]) / "results.json").read_text()), Path(sys.argv[2])
    options = {c["name"]: c["options"] for cs in results["candidates"].values() for c in cs}
    pooled: dict[str, list] = {}
    for fold in results["folds"]:
        if fold["cost"] != TRAVERSABLE:
            continue
        specs, runs, variants = fold_variants(cache, fold, options)
        members = variants[fold["calibration"]["chosen"]]
        found: dict[str, list] = {key: [] for key in (*MAPS, *(f"truth_{m}" for m in MAPS), "range", "unknown")}
        seen: set[int] = set()
        for path in specs[min(specs)]["predict"]:
            run = runs[cache / path]
            terrain, seed = terrain_of_run(run.source)
            if seed in seen:
                continue
            seen.add(seed)
            maps = {"own": run.map, "noise_free": true_map(terrain, members[0].channels),
                    "surveyed": mapped(terrain, run.robot, seed)}
            for name, observed in maps.items():
                p = np.mean([score(m, observed, heading="all").mean for m in members], axis=0)
                keep = np.isfinite(p)
                found[name].append(p[keep])
                found[f"truth_{name}"].append(stuck_mask(terrain, run.robot, p.shape[0])[keep].astype(np.float64))
                if name == "own":
                    found["range"].append(np.broadcast_to(range_from_path(run), p.shape)[keep])
                    found["unknown"].append(float(np.isnan(run.map.layer("elevation")).mean()))
        line = {"fold": fold["fold"], "terrains": len(seen), **summary(found)}
        for key, values in found.items():
            pooled.setdefault(key, []).extend(values)
        print(json.dumps(line), flush=True)
    print(json.dumps({"pooled_over_folds": True, **summary(pooled)}))
