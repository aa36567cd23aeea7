"""The generalization protocol's scores, table and figures, from its cached trainings."""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np

from costmodel.core.traversability import TRAVERSABLE
from costmodel.experiments import generalization_classify as classify
from costmodel.model.ensemble import sigma, sigma_floor
from costmodel.experiments.generalization import PIONEER, Fold, Sizes, summary_line, write_json
from costmodel.experiments.geometric import LinearGeometric, pose_features
from costmodel.experiments.scores import coverage, predictor_scores
from costmodel.experiments.tasks import load_predictions, model_dir
from costmodel.io.model_files import CARD_FILE
from costmodel.core.robots import get_robot
from costmodel.core.run import Run
from costmodel.model.samples import (DEFAULT_MAX_UNKNOWN_FRACTION, max_unknown_cells, unknown_counts, window_start,
                               windows_on_map)
from costmodel.learn.metrics import rmse

PREDICTORS = ("model", "constant", "linear_geometric")
# the targets of issue 13 on the ratio to the constant (pooled held-out poses)
RATIO_TARGETS = {(PIONEER, "velocity"): 0.8, (PIONEER, "difference"): 0.85, (PIONEER, "slope"): 0.6,
                 ("scarab2", "velocity"): 0.7, ("scarab2", "slope"): 0.7, ("scarab2", "difference"): 0.7,
                 ("spot", "angle"): 0.9}


def scorable(run: Run, window: int, max_unknown_fraction: float = DEFAULT_MAX_UNKNOWN_FRACTION) -> np.ndarray:
    """Poses whose window a model of ``window`` cells scores (on the map, few unknown cells)."""
    from costmodel.model.features import unknown_cells

    rows, cols = run.pose_cells()
    ok = windows_on_map(rows, cols, run.map.shape, window)
    counts = unknown_counts(unknown_cells(run.map.stack(list(run.map.layers))), window)
    ok[ok] = counts[window_start(rows[ok], window), window_start(cols[ok], window)] <= max_unknown_cells(
        window, max_unknown_fraction)
    return ok


@dataclass
class Poses:
    """Every held-out pose of one data set and cost, over its outer folds."""

    fold: np.ndarray
    run: np.ndarray          # run file stem
    t: np.ndarray
    measured: np.ndarray
    model: np.ndarray        # the ensemble's mean
    sigma: np.ndarray
    single: np.ndarray       # member 0 alone: one training run
    constant: np.ndarray
    linear: np.ndarray
    label: np.ndarray | None

    def of_fold(self, k: int) -> np.ndarray:
        return self.fold == k


def fold_poses(fold: Fold, runs: dict[Path, Run], cache: Path, pioneer_data: Path, results: dict,
               features: dict[Path, np.ndarray]) -> dict[str, np.ndarray]:
    """The held-out poses of one outer fold with every predictor's cost."""
    from costmodel.datasets.pioneer import pose_labels

    window = get_robot(fold.dataset.robot).window
    train = [runs[cache / p] for p in fold.train_runs]
    train_paths = [cache / p for p in fold.train_runs]
    usable = [scorable(run, window) & np.isfinite(run.cost(fold.cost)) & (run.cost(fold.cost) > 0) for run in train]
    y_train = np.concatenate([run.cost(fold.cost)[ok] for run, ok in zip(train, usable)])
    level = float(np.mean(y_train))
    linear = LinearGeometric(np.concatenate([features[p][ok] for p, ok in zip(train_paths, usable)]), y_train)
    member_predictions = [load_predictions(cache, key) for key in fold.members]
    floor = sigma_floor([{"metrics": {"val": results[key]["val"]}} for key in fold.members])
    parts: dict[str, list] = {name: [] for name in ("run", "t", "measured", "model", "sigma", "single", "linear",
                                                    "label")}
    for rel in fold.test_runs:
        path = cache / rel
        run = runs[path]
        members = np.stack([found[path.stem] for found in member_predictions]).astype(np.float64)
        y = run.cost(fold.cost)
        keep = np.isfinite(y) & (y > 0) & np.isfinite(members).all(axis=0)
        parts["run"].append(np.full(int(keep.sum()), path.stem))
        parts["t"].append(run.trajectory.t[keep])
        parts["measured"].append(y[keep])
        parts["model"].append(members.mean(axis=0)[keep])
        parts["sigma"].append(sigma(members, floor)[keep] if members.shape[0] > 1 else np.full(int(keep.sum()), np.nan))
        parts["single"].append(members[0][keep])
        parts["linear"].append(linear.predict(features[path][keep]))
        parts["label"].append(pose_labels(run, pioneer_data)[keep] if fold.dataset.name == PIONEER
                              else np.full(int(keep.sum()), np.nan))
    found = {name: np.concatenate(values) for name, values in parts.items()}
    found["constant"] = np.full(found["measured"].shape, level)
    found["fold"] = np.full(found["measured"].shape, fold.index)
    fold.record = {"dataset": fold.dataset.name, "cost": fold.cost, "fold": fold.index,
                   "test_terrains": fold.test_terrains, "test_runs": [Path(p).stem for p in fold.test_runs],
                   "train_runs": len(fold.train_runs), "chosen": fold.chosen, "inner_rmse": fold.inner_rmse,
                   "sigma_floor": floor, "constant_level": level, "linear": linear.record(),
                   "members": [member_record(cache, key, results[key]) for key in fold.members]}
    return found


def label_fold_poses(fold: Fold, runs: dict[Path, Run], cache: Path, results: dict,
                     features: dict[Path, np.ndarray]) -> dict[str, np.ndarray]:
    """The held-out poses of one outer fold of the traversable label, with each predictor's
    P(not traversable) (``costmodel.experiments.generalization_classify``), the members' mean
    under the calibration the fold chose and under each variant (``model_<scope>`` of ``CALIBRATION_SCOPES``);
    ``fold.maps``: the chosen members' costmaps of its simulated terrains against ``stuck_mask``."""
    from costmodel.model.loading import load_model
    from costmodel.model.predictions import pose_predictions

    window = get_robot(fold.dataset.robot).window
    train_paths = [cache / p for p in fold.train_runs]
    usable = [scorable(runs[p], window) & np.isfinite(runs[p].cost(fold.cost)) for p in train_paths]
    baselines = classify.Baselines.fit(np.concatenate([features[p][ok] for p, ok in zip(train_paths, usable)]),
                                       np.concatenate([runs[p].cost(fold.cost)[ok] for p, ok in zip(train_paths, usable)]))
    models, calibration = classify.calibration_variants(
        [load_model(model_dir(cache, key)) for key in fold.members],
        [classify.member_val_runs(cache, key, runs) for key in fold.members])
    floor = sigma_floor([{"metrics": {"val": results[key]["val"]}} for key in fold.members])
    parts: list[dict] = []
    for rel in fold.test_runs:
        path = cache / rel
        run = runs[path]
        members = {scope: np.stack([pose_predictions(model, run) for model in models[scope]]).astype(np.float64)
                   for scope in classify.CALIBRATION_SCOPES}
        y = run.cost(fold.cost)
        keep = np.isfinite(y) & np.logical_and.reduce([np.isfinite(m).all(axis=0) for m in members.values()])
        chosen = members[calibration["chosen"]]
        spread = sigma(chosen, floor)[keep] if chosen.shape[0] > 1 else np.full(int(keep.sum()), np.nan)
        parts.append({"measured": y[keep], **classify.fold_part(baselines, features[path][keep],
                                                                 chosen.mean(axis=0)[keep], spread),
                      **{f"model_{scope}": m.mean(axis=0)[keep] for scope, m in members.items()}})
    fold.maps = classify.costmap_truth(models[calibration["chosen"]], [runs[cache / rel] for rel in fold.test_runs])
    fold.record = {"dataset": fold.dataset.name, "cost": fold.cost, "fold": fold.index,
                   "test_terrains": fold.test_terrains, "test_runs": [Path(p).stem for p in fold.test_runs],
                   "train_runs": len(fold.train_runs), "chosen": fold.chosen, "inner_rmse": fold.inner_rmse,
                   "sigma_floor": floor, **baselines.record(), "calibration": calibration,
                   "members": [member_record(cache, key, results[key]) for key in fold.members]}
    return {key: np.concatenate([part[key] for part in parts]) for key in parts[0]}


def member_record(cache: Path, key: str, result: dict) -> dict:
    """What a member's training decided: validation scores, fall-back (and its shrinkage α, from
    the saved card), the epoch kept and the epochs run."""
    import json

    card = json.loads((model_dir(cache, key) / CARD_FILE).read_text())
    fallback = card["training"].get("fallback") or {}
    return {**{name: result[name] for name in ("val", "fallback", "best_epoch", "epochs_run")},
            "alpha": fallback.get("alpha"), "validation_split": card["training"].get("validation_split")}


def aggregate(folds: list[Fold], runs: dict[Path, Run], cache: Path, pioneer_data: Path, results: dict) -> dict:
    """``{data set: {cost: {"scores": {predictor: scores}, "poses": Poses, "folds": [...]}}}``."""
    features = {path: pose_features(run) for path, run in runs.items()}
    found: dict[str, dict] = {}
    for fold in folds:
        entry = found.setdefault(fold.dataset.name, {}).setdefault(fold.cost, {"parts": [], "folds": []})
        entry["parts"].append(label_fold_poses(fold, runs, cache, results, features) if classify.is_label(fold.cost)
                              else fold_poses(fold, runs, cache, pioneer_data, results, features))
        entry["folds"].append(fold)
    for name, costs in found.items():
        for cost, entry in costs.items():
            parts = entry.pop("parts")
            if classify.is_label(cost):
                entry["joined"] = {key: np.concatenate([part[key] for part in parts]) for key in parts[0]}
                entry["scores"] = classify.label_scores(entry["joined"], {
                    key: np.concatenate([fold.maps[key] for fold in entry["folds"]]) for key in ("p", "truth")})
                entry["baselines"] = [fold.record for fold in entry["folds"]]
                continue
            joined = {key: np.concatenate([part[key] for part in parts])
                      for key in ("fold", "run", "t", "measured", "model", "sigma", "single", "constant", "linear",
                                  "label")}
            if name != PIONEER:
                joined["label"] = None
            poses = Poses(**joined)
            entry["poses"] = poses
            entry["scores"] = scores_of(poses)
            for fold in entry["folds"]:
                at = poses.of_fold(fold.index)
                constant = rmse(poses.constant[at], poses.measured[at])
                fold.record.update(poses=int(at.sum()), constant_rmse=constant,
                                   single_ratio=rmse(poses.single[at], poses.measured[at]) / constant,
                                   model_ratio=rmse(poses.model[at], poses.measured[at]) / constant,
                                   linear_ratio=rmse(poses.linear[at], poses.measured[at]) / constant)
    return found


def scores_of(poses: Poses) -> dict[str, dict]:
    """Scores of the three predictors over all held-out poses (the ``--json`` line's inner dicts)."""
    constant = rmse(poses.constant, poses.measured)
    out = {"model": predictor_scores(poses.model, poses.measured, constant, poses.label),
           "constant": predictor_scores(poses.constant, poses.measured, constant, poses.label),
           "linear_geometric": predictor_scores(poses.linear, poses.measured, constant, poses.label)}
    if np.isfinite(poses.sigma).all():
        out["model"]["coverage_2sigma"] = coverage(poses.model, poses.sigma, poses.measured, 2.0)
    single = []
    for k in np.unique(poses.fold):
        at = poses.of_fold(k)
        single.append(rmse(poses.single[at], poses.measured[at]) / rmse(poses.constant[at], poses.measured[at]))
    out["model"]["single_run_max_ratio"] = float(max(single))
    out["model"]["poses"] = int(poses.measured.size)
    return out


# --- outputs -----------------------------------------------------------------------------------

def _f(value, digits: int = 3) -> str:
    return "—" if value is None else f"{value:.{digits}f}"


def table_lines(found: dict, folds: list[Fold], size: Sizes, run_info: dict) -> list[str]:
    lines = ["# Generalization: costs on terrain no model saw (leave-terrain-out, nested)", "",
             "Every pose below was predicted by models that never saw its terrain (a heightmap of the public "
             "Pioneer runs, a terrain seed of the simulated robots); the recipe of each outer fold was chosen by "
             "an inner cross-validation on its training terrains only. Model: the mean of "
             f"{size.members} members; single run: member 0 alone; constant: the training poses' mean cost; "
             "linear geometric: least squares on robot-frame map features (costmodel/experiments/geometric.py). "
             "Ratios are RMSE / the constant's RMSE on the same poses.", ""]
    lines += ["| data set | cost | poses | model RMSE | constant RMSE | linear RMSE | model / constant | "
              "linear / constant | target | single run, worst fold / constant | Spearman model / linear | "
              "AUC model / linear | ±2σ coverage |", "|" + "---|" * 13]
    for name, costs in found.items():
        for cost, entry in costs.items():
            s = entry["scores"]
            model, constant, linear = s["model"], s["constant"], s["linear_geometric"]
            target = RATIO_TARGETS.get((name, cost))
            auc = (f"{_f(model.get('auc'))} / {_f(linear.get('auc'))}" if "auc" in model else "—")
            lines.append(f"| {name} | {cost} | {model['poses']} | {_f(model['rmse'])} | {_f(constant['rmse'])} | "
                         f"{_f(linear['rmse'])} | **{_f(model['ratio_to_constant'])}** | "
                         f"{_f(linear['ratio_to_constant'])} | {'≤ ' + str(target) if target else '—'} | "
                         f"{_f(model['single_run_max_ratio'])} | {_f(model['spearman'])} / {_f(linear['spearman'])} | "
                         f"{auc} | {_f(model.get('coverage_2sigma'))} |")
    lines += ["", "## Outer folds", "",
              "| data set | cost | fold | held-out terrains | poses | chosen | inner RMSE by candidate | "
              "single / constant | model / constant | linear / constant | members' α (0: constant) |",
              "|" + "---|" * 11]
    for fold in folds:
        r = fold.record
        inner = ", ".join(f"{k} {v:.3f}" for k, v in r["inner_rmse"].items()) or "—"
        alphas = ", ".join("—" if m["alpha"] is None else f"{m['alpha']:g}" for m in r["members"])
        terrains = ", ".join(t.split(":", 1)[-1][:12] for t in r["test_terrains"])
        lines.append(f"| {r['dataset']} | {r['cost']} | {r['fold']} | {terrains} | {r['poses']} | {r['chosen']} | "
                     f"{inner} | {r['single_ratio']:.3f} | {r['model_ratio']:.3f} | {r['linear_ratio']:.3f} | "
                     f"{alphas} |")
    chosen: dict[str, dict[str, int]] = {}
    for fold in folds:
        counts = chosen.setdefault(fold.dataset.name, {c.name: 0 for c in fold.dataset.candidates})
        counts[fold.chosen] += 1
    lines += ["", "Chosen by the inner cross-validation (outer folds × costs): " + "; ".join(
        f"{name}: " + ", ".join(f"{c} {n}" for c, n in counts.items()) for name, counts in chosen.items()) + "."]
    lines += ["", "## Candidates", ""]
    lines += [f"* {d.name}, `{c.name}`: {c.options or 'the default recipe'}" for d in size.datasets
              for c in d.candidates]
    lines += ["", "## Run", ""] + [f"* {key}: {value}" for key, value in run_info.items()] + [""]
    return lines


def write_outputs(out: Path, found: dict, folds: list[Fold], size: Sizes, run_info: dict, runs: dict,
                  cache: Path) -> dict:
    from costmodel.experiments import generalization_figures as figures

    line = summary_line(found)
    labels = {name: costs.pop(TRAVERSABLE) for name, costs in found.items() if TRAVERSABLE in costs}
    found = {name: costs for name, costs in found.items() if costs}
    paths = [figures.scatter(out / "generalization_scatter.png", found),
             figures.calibration(out / "generalization_calibration.png", found),
             figures.along_runs(out / "generalization_runs.png", found),
             figures.held_out_costmaps(out / "generalization_costmaps.png", found, runs, cache)] if found else []
    if labels:
        paths.append(classify.reliability_diagram(out / "generalization_reliability.png", labels))
    regression = [fold for fold in folds if not classify.is_label(fold.cost)]
    lines = table_lines(found, regression, size, run_info)
    lines[lines.index("## Outer folds") - 1:lines.index("## Outer folds") - 1] = classify.table_lines(labels)
    lines += ["## Figures", ""] + [f"![{p.stem}]({p.name})" for p in paths] + [""]
    (out / "TABLE.md").write_text("\n".join(lines))
    write_json(out / "results.json", {"summary": line, "folds": [fold.record for fold in folds], "run": run_info,
                                      "candidates": {d.name: [{"name": c.name, "options": c.options}
                                                              for c in d.candidates] for d in size.datasets},
                                      "sizes": {"inner_folds": size.inner_folds, "members": size.members,
                                                "epochs": size.epochs, "patience": size.patience}})
    return line
