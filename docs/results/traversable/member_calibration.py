"""Calibration of the members against their mean, on the held-out poses of a run of the label's
generalization rows (measure.py), for docs/results.md (issue 28, round 4):

    python docs/results/traversable/member_calibration.py RESULTS_DIR CACHE

For every outer fold of RESULTS_DIR/results.json, its members (found in CACHE by their training
spec: the fold's held-out runs, the chosen candidate's options, seeds 0..M-1) and their
predictions of the held-out runs (trained by this code: run it on the code that ran RESULTS_DIR); pooled over the folds: ECE (10 bins) and AUC of each member
alone, of the members' mean and (three members or more) of the first k members' mean, and the
mean P against the rate of the label. Prints one JSON line; nothing is trained."""
import json
import sys
from pathlib import Path

import numpy as np

from costmodel.core.traversability import TRAVERSABLE
from costmodel.experiments.tasks import load_predictions, task_key
from costmodel.io.h5files import read_run
from costmodel.learn.metrics import auc, ece


def member_dirs(cache: Path, test_runs: list[str], options: dict) -> dict[int, Path]:
    """The seed → model folder of the members whose spec predicts ``test_runs`` with ``options``,
    trained by this code (the folder's name is the spec's key under this code's digest)."""
    found = {}
    for spec_file in (cache / "models").glob("*/spec.json"):
        spec = json.loads(spec_file.read_text())
        if (spec["cost"] == TRAVERSABLE and [Path(p).stem for p in spec["predict"]] == test_runs
                and {k: v for k, v in spec["options"].items() if k != "patience"} == options
                and task_key(spec) == spec_file.parent.name):
            found[spec["seed"]] = spec_file.parent
    return found


def fold_members(results: dict, cache: Path):
    """For each outer fold of the label's ``results`` (a ``measure.py`` results.json): the fold,
    its members' folders by seed (:func:`member_dirs`), every run its members' specs name (by
    path), the members in seed order and the fold's held-out runs."""
    from costmodel import load_model

    options = {c["name"]: c["options"] for cs in results["candidates"].values() for c in cs}
    for fold in results["folds"]:
        if fold["cost"] != TRAVERSABLE:
            continue
        dirs = member_dirs(cache, fold["test_runs"], options[fold["chosen"]])
        specs = {seed: json.loads((folder / "spec.json").read_text()) for seed, folder in dirs.items()}
        runs = {cache / path: read_run(cache / path) for spec in specs.values() for path in spec["runs"] + spec["predict"]}
        models = [load_model(dirs[seed]) for seed in sorted(dirs)]
        yield fold, dirs, runs, models, [runs[cache / path] for path in specs[min(specs)]["predict"]]


if __name__ == "__main__":
    results, cache = json.loads((Path(sys.argv[1]) / "results.json").read_text()), Path(sys.argv[2])
    options = {c["name"]: c["options"] for cs in results["candidates"].values() for c in cs}
    pooled: dict[str, list] = {"y": []}
    for fold in results["folds"]:
        dirs = member_dirs(cache, fold["test_runs"], options[fold["chosen"]])
        if len(dirs) != len(fold["members"]):
            raise SystemExit(f"fold {fold['fold']}: {len(dirs)} members found in {cache}, not {len(fold['members'])}")
        predictions = [load_predictions(cache, dirs[seed].name) for seed in sorted(dirs)]
        spec = json.loads((dirs[0] / "spec.json").read_text())
        for rel in spec["predict"]:
            y = read_run(cache / rel).cost(TRAVERSABLE)
            members = np.stack([found[Path(rel).stem] for found in predictions]).astype(np.float64)
            keep = np.isfinite(y) & np.isfinite(members).all(axis=0)
            pooled["y"].append(y[keep])
            for k, p in enumerate(members):
                pooled.setdefault(f"member {k}", []).append(p[keep])
            pooled.setdefault("mean", []).append(members.mean(axis=0)[keep])
            for k in range(2, len(members)):   # fewer members: the first k of the same ensemble
                pooled.setdefault(f"mean of the first {k}", []).append(members[:k].mean(axis=0)[keep])
    y = np.concatenate(pooled.pop("y"))
    out = {"poses": int(y.size), "rate": round(float(y.mean()), 4)}
    for name, parts in pooled.items():
        p = np.concatenate(parts)
        out[name] = {"ece": round(ece(p, y), 4), "auc": round(float(auc(p, y)), 4), "mean_p": round(float(p.mean()), 4)}
    print(json.dumps(out))
