"""The label rows' held-out simulated terrains scored on their **surveyed** map against
``stuck_mask``, for docs/results.md (issue 28, round 7):

    python docs/results/traversable/survey_auc.py RESULTS_DIR CACHE

The protocol's own figure (``vs_stuck_mask`` in RESULTS_DIR/results.json) scores each held-out
run's map: what that one run sensed from its own trajectory, a part of the terrain seen from
where the robot drove. A planner plans on a map of the whole terrain; here each held-out
terrain (regenerated from the run's source) is observed as bench/paths.py observes its test
terrains (``bench.paths.mapped``: sensed from poses 1 m apart) and scored by the fold's members
(found in CACHE by their training spec, as member_calibration.py finds them), with each
member's own calibration and with the pooled one (``calibration_variants``); the mean P of
every scored cell and heading bin against ``stuck_mask`` at the model's bins. Prints one JSON
line per fold and one pooled; nothing is trained."""
import json
import sys
from pathlib import Path

import numpy as np

from bench.paths import mapped
from costmodel.core.traversability import TRAVERSABLE
from costmodel.experiments.generalization_classify import calibration_variants, member_val_runs
from costmodel.io.h5files import read_run
from costmodel.learn.metrics import auc
from costmodel.model.costmaps import score
from costmodel.model.loading import load_model
from costmodel.sim import generate_terrain, stuck_mask
from member_calibration import member_dirs


def terrain_of_run(source: str):
    """The simulated terrain a run's source names, and its seed."""
    fields = dict(part.split("=", 1) for part in source.removeprefix("sim:").split(";"))
    seed = int(fields["terrain_seed"])
    return generate_terrain(seed, areas=tuple(fields["areas"].split(",")), size_m=float(fields["size_m"])), seed


def fold_variants(cache: Path, fold: dict, options: dict) -> tuple[dict, dict, dict]:
    """An outer ``fold``'s member specs (seed → spec, found in ``cache`` by ``member_dirs``), the
    runs they name (path → Run) and its members as trained and with the pooled map
    (``calibration_variants``; ``options``: candidate name → its options)."""
    dirs = member_dirs(cache, fold["test_runs"], options[fold["chosen"]])
    specs = {seed: json.loads((folder / "spec.json").read_text()) for seed, folder in dirs.items()}
    runs = {cache / path: read_run(cache / path) for spec in specs.values() for path in spec["runs"] + spec["predict"]}
    models = [load_model(dirs[seed]) for seed in sorted(dirs)]
    variants, _ = calibration_variants(models, [member_val_runs(cache, dirs[seed].name, runs) for seed in sorted(dirs)])
    return specs, runs, variants


if __name__ == "__main__":
    results, cache = json.loads((Path(sys.argv[1]) / "results.json").read_text()), Path(sys.argv[2])
    options = {c["name"]: c["options"] for cs in results["candidates"].values() for c in cs}
    pooled: dict[str, list] = {"member": [], "pooled": [], "truth": []}
    for fold in results["folds"]:
        if fold["cost"] != TRAVERSABLE:
            continue
        specs, runs, variants = fold_variants(cache, fold, options)
        seen: dict[int, object] = {}
        for path in specs[min(specs)]["predict"]:
            terrain, seed = terrain_of_run(runs[cache / path].source)
            seen.setdefault(seed, terrain)
        robot = runs[cache / path].robot
        found: dict[str, list] = {"member": [], "pooled": [], "truth": []}
        for seed, terrain in seen.items():
            observed = mapped(terrain, robot, seed)
            for scope in ("member", "pooled"):
                p = np.mean([score(m, observed, heading="all").mean for m in variants[scope]], axis=0)
                keep = np.isfinite(p)
                found[scope].append(p[keep])
            found["truth"].append(stuck_mask(terrain, robot, p.shape[0])[keep].astype(np.float64))
        truth = np.concatenate(found["truth"])
        line = {"fold": fold["fold"], "chosen": fold["chosen"], "calibration": fold["calibration"]["chosen"],
                "terrains": len(seen), "cells_bins": int(truth.size), "stuck_share": round(float(truth.mean()), 4)}
        for scope in ("member", "pooled"):
            line[f"auc_{scope}"] = round(float(auc(np.concatenate(found[scope]), truth)), 4)
            pooled[scope].append(np.concatenate(found[scope]))
        pooled["truth"].append(truth)
        print(json.dumps(line), flush=True)
    truth = np.concatenate(pooled["truth"])
    print(json.dumps({"pooled_over_folds": True, "cells_bins": int(truth.size), "stuck_share": round(float(truth.mean()), 4),
                      **{f"auc_{scope}": round(float(auc(np.concatenate(pooled[scope]), truth)), 4)
                         for scope in ("member", "pooled")}}))
