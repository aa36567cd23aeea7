"""The generalization protocol's rows for the traversability label (``costmodel.core.traversability``):
the classifier's P(not traversable) on held-out terrain beside two baselines fitted on the same
folds' training terrains — the **best single geometric feature** (of
``costmodel.experiments.geometric.FEATURES``, the one with the highest training-pose AUC, mapped
to a probability by a one-feature logistic fit) and a **logistic regression** on all of them —
and the constant (the training poses' rate). Scores pool the held-out poses of every outer fold:
AUC, Brier score, ECE over 10 bins (``costmodel.learn.metrics.classification_scores``); a
reliability diagram per data set. On simulated terrain the model's whole costmap is also scored
against the simulator's truth: the members' mean P of every cell and heading bin of each
held-out terrain's map (``heading="all"``) against ``costmodel.sim.truth.stuck_mask`` there (1:
the robot makes no headway; the terrain regenerated from the run's source), AUC and ECE over
every scored cell and bin — the robots' own poses seldom stand on such cells.

**Calibration** (issue 28): each fold's members come calibrated each on its own validation
terrains; beside that, one map fitted on the members' pooled out-of-fold validation poses
(``costmodel.learn.pooled_calibration``), folded into copies of the members, and the logistic
stacks of those pooled members' score and the geometric features (``costmodel.learn.stacking``:
on roughness, on seven features; data in each card, as ``terrex train --cost traversable``
stores them). Which the fold's model uses is chosen on its training terrain only, by leaving one
of the members' validation terrains out at a time (lower Brier score): the stacks' choice against
the pooled map first, and where that is the map, ``pooled_calibration.cross_validated``'s between
each member's own and the pooled one; the held-out scores of every variant are reported beside
the chosen one's."""

from __future__ import annotations

import json
import re
from collections.abc import Sequence
from dataclasses import dataclass
from functools import lru_cache
from pathlib import Path

import numpy as np
from costmodel.core.run import Run
from costmodel.core.traversability import TRAVERSABLE
from costmodel.experiments.geometric import FEATURES
from costmodel.experiments.tasks import model_dir
from costmodel.learn.logistic import Logistic
from costmodel.learn.metrics import ECE_BINS, auc, classification_scores
from costmodel.learn.recipe import DEFAULT_RECIPE

PREDICTORS = ("model", "best_feature", "logistic", "constant")
STACKS = ("stack_roughness", "stack")   # the stacks of costmodel.learn.stacking.CANDIDATES
# each member's own calibration, one pooled over them, or a stack on the pooled members' score
CALIBRATION_SCOPES = ("member", "pooled", *STACKS)
SCOPE_NAMES = {"member": "members' own", "pooled": "pooled", "stack_roughness": "stack on roughness",
               "stack": "stack on 7 features"}


@dataclass
class Baselines:
    """The baselines fitted on one fold's training poses."""

    feature: int
    single: Logistic
    logistic: Logistic
    rate: float

    @classmethod
    def fit(cls, features: np.ndarray, labels: np.ndarray) -> Baselines:
        aucs = [auc(features[:, k], labels) or 0.5 for k in range(features.shape[1])]
        best = int(np.argmax(np.abs(np.asarray(aucs) - 0.5)))   # either sign ranks: the logistic fit orients it
        return cls(best, Logistic(features[:, [best]], labels), Logistic(features, labels), float(labels.mean()))

    def record(self) -> dict:
        return {"best_feature": FEATURES[self.feature], "rate": self.rate}


def is_label(cost: str) -> bool:
    return cost == TRAVERSABLE


def fold_part(baselines: Baselines, features: np.ndarray, model: np.ndarray, sigma: np.ndarray) -> dict:
    """Each predictor's P(not traversable) at held-out poses (features ``[N, F]``)."""
    return {"model": model, "sigma": sigma, "best_feature": baselines.single.predict(features[:, [baselines.feature]]),
            "logistic": baselines.logistic.predict(features), "constant": np.full(model.shape, baselines.rate)}


def member_val_runs(cache: Path, key: str, runs: dict[Path, Run]) -> list[Run]:
    """The validation runs member ``key``'s training drew (``validation_split`` with its seed,
    ``val_fraction`` and ``val_split`` over its training runs, as ``costmodel.train`` does)."""
    from costmodel.core.traversability import with_label
    from costmodel.learn.splits import matched_on, split_runs

    spec = json.loads((model_dir(cache, key) / "spec.json").read_text())
    fraction = spec["options"].get("val_fraction", DEFAULT_RECIPE.val_fraction)
    matched = matched_on(spec["options"].get("val_split", DEFAULT_RECIPE.val_split), TRAVERSABLE)
    return split_runs([with_label(runs[cache / path]) for path in spec["runs"]], fraction, spec["seed"], matched)[1]


def calibration_variants(models: Sequence, val_runs: Sequence[Sequence[Run]]) -> tuple[dict[str, list], dict]:
    """The fold's members as trained (``"member"``: each calibrated on its own validation
    terrains), with the pooled map (``"pooled"``) and with each stack on the pooled members
    (``"stack_roughness"``, ``"stack"``: ``costmodel.learn.stacking``, fitted on the members'
    out-of-fold validation poses; the pooled members where a network of one heading bin cannot
    have it), and the record: the pooled map, the cross-validated comparisons on the training
    terrain and the calibration they chose (``chosen``: a stack where the stack's leave-one-terrain-out
    choice is one, else the lower Brier score of member and pooled)."""
    from costmodel.core.robots import get_robot
    from costmodel.learn.pooled_calibration import calibrate_pooled, cross_validated, out_of_fold
    from costmodel.learn.stacking import PLATT, candidates_for, choose_stack, fitted_head, stack_poses
    from costmodel.model.stacked import stacked

    parts = [out_of_fold(model, runs) for model, runs in zip(models, val_runs)]
    pooled = calibrate_pooled(models, parts)
    check = cross_validated(parts)
    record = {key: value for key, value in pooled[0].card["training"]["calibration"].items() if key != "member"}
    footprint = get_robot(models[0].robot).footprint
    poses = [stack_poses(model, runs, footprint) for model, runs in zip(pooled, val_runs)]
    _, stack = choose_stack(poses, models[0].headings, footprint)
    variants = {"member": list(models), "pooled": pooled}
    for name in STACKS:
        head = fitted_head(name, poses, footprint) if name in candidates_for(models[0].headings) else None
        variants[name] = pooled if head is None else [stacked(model, head, {**stack, "variant": name})
                                                      for model in pooled]
    chosen = stack["chosen"] if stack["chosen"] != PLATT else check["better"]
    return variants, {"chosen": chosen, "check": check, "pooled": record, "stack": stack}


@lru_cache(maxsize=8)
def _stuck_mask(robot: str, source: str, headings: int) -> np.ndarray:
    from costmodel.sim import generate_terrain
    from costmodel.sim.truth import stuck_mask

    fields = dict(part.split("=", 1) for part in source.removeprefix("sim:").split(";"))
    terrain = generate_terrain(int(fields["terrain_seed"]), areas=tuple(fields["areas"].split(",")),
                               size_m=float(fields["size_m"]))
    return stuck_mask(terrain, robot, headings).astype(np.float64)


def costmap_truth(models: list, runs: list[Run]) -> dict[str, np.ndarray]:
    """``{"p": mean P, "truth": stuck_mask}`` over every scored cell and heading bin of the maps of
    the held-out simulated ``runs`` (each terrain once), by the members ``models``; empty arrays
    for runs that are not simulated."""
    from costmodel.model.costmaps import score

    seen: dict[str, Run] = {}
    for run in runs:
        if run.source.startswith("sim:"):
            seen.setdefault(re.sub(r"^sim:seed=\d+;", "sim:", run.source), run)   # runs on one terrain: once
    p, truth = [np.empty(0)], [np.empty(0)]
    for key, run in seen.items():
        mean = np.mean([score(model, run.map, heading="all").mean for model in models], axis=0)
        stuck = _stuck_mask(run.robot, key, mean.shape[0])
        keep = np.isfinite(mean)
        p.append(mean[keep])
        truth.append(stuck[keep])
    return {"p": np.concatenate(p), "truth": np.concatenate(truth)}


def label_scores(joined: dict[str, np.ndarray], maps: dict[str, np.ndarray]) -> dict[str, dict]:
    """Scores of every predictor over all held-out poses (``joined["measured"]``: the label), and
    the model's costmaps against ``stuck_mask`` (``maps``: :func:`costmap_truth` pooled;
    ``vs_stuck_mask``: AUC, ECE, the share of stuck cells and bins, their number)."""
    out = {name: classification_scores(joined[name], joined["measured"]) for name in PREDICTORS}
    out["model"]["poses"] = int(joined["measured"].size)
    out["model"]["calibrations"] = {scope: classification_scores(joined[f"model_{scope}"], joined["measured"])
                                    for scope in CALIBRATION_SCOPES}
    if maps["truth"].size:
        found = classification_scores(maps["p"], maps["truth"])
        out["model"]["vs_stuck_mask"] = {"auc": found["auc"], "ece": found["ece"], "stuck_rate": found["positive_rate"],
                                         "cells": found["n"]}
    return out


def table_lines(found: dict) -> list[str]:
    """The label's rows of TABLE.md (``found``: data set → its traversable entry)."""
    lines = ["", "## The traversable label: P(not traversable) on held-out terrain", "",
             "Label 1: the robot advanced less than d along its heading within T s while commanded forward "
             "(costmodel/core/traversability.py; the Pioneer's: the source paper's). Model: the calibrated "
             "classifier (mean of the members); best feature: the geometric feature with the highest training AUC, "
             "through a one-feature logistic fit; logistic: logistic regression on all the geometric features; "
             f"constant: the training rate. ECE over {ECE_BINS} bins.", "",
             "| data set | poses | not traversable | AUC model / best feature / logistic | Brier model / best feature / "
             "logistic / constant | ECE model / best feature / logistic | model's costmaps vs stuck_mask: AUC, ECE "
             "(stuck share of cells × bins) | best features (folds) |",
             "|" + "---|" * 8]
    for name, entry in found.items():
        s = entry["scores"]


        features = ", ".join(sorted({f["best_feature"] for f in entry["baselines"]}))
        truth = s["model"].get("vs_stuck_mask")
        truth = f"{_f(truth['auc'])}, {_f(truth['ece'])} ({truth['stuck_rate']:.3f})" if truth else "—"
        lines.append(f"| {name} | {s['model']['n']} | {s['model']['positive_rate']:.3f} | "
                     f"**{_row(s, 'auc', PREDICTORS[:3])}** | {_row(s, 'brier', PREDICTORS)} | "
                     f"**{_row(s, 'ece', PREDICTORS[:3])}** | {truth} | {features} |")
    lines += ["", "Calibration of the model, chosen per outer fold on its training terrain (leave one of the members' "
              "validation terrains out, lower Brier score): each member's own map, one map fitted on the members' "
              "pooled out-of-fold validation poses (costmodel/learn/pooled_calibration.py), or a logistic stack of "
              "the pooled members' score and the geometric features, on roughness or on seven features "
              "(costmodel/learn/stacking.py). Held-out scores of each used in every fold:", "",
              "| data set | chosen (folds) | " + " | ".join(f"AUC / Brier / ECE, {SCOPE_NAMES[scope]}"
                                                     for scope in CALIBRATION_SCOPES) + " |",
              "|" + "---|" * (2 + len(CALIBRATION_SCOPES))]
    for name, entry in found.items():
        by_scope = entry["scores"]["model"]["calibrations"]
        chosen = [f["calibration"]["chosen"] for f in entry["baselines"]]
        counts = ", ".join(f"{scope} in {chosen.count(scope)}" for scope in CALIBRATION_SCOPES)
        lines.append(f"| {name} | {counts} | " + " | ".join(
            " / ".join(_f(by_scope[scope][key]) for key in ("auc", "brier", "ece")) for scope in CALIBRATION_SCOPES)
            + " |")
    return lines + [""]


def _f(value: float | None) -> str:
    return "—" if value is None else f"{value:.3f}"


def _row(scores: dict, key: str, names: tuple[str, ...]) -> str:
    return " / ".join(_f(scores[name][key]) for name in names)


def reliability_diagram(path: Path, found: dict) -> Path:
    """Observed rate of "not traversable" against the predicted P in 10 bins, per data set and
    predictor, with the poses per bin."""
    import matplotlib.pyplot as plt

    from costmodel import render

    fig, axes = plt.subplots(1, len(found), figsize=(4.6 * len(found), 4.2), squeeze=False)
    edges = np.linspace(0, 1, ECE_BINS + 1)
    for ax, (name, entry) in zip(axes[0], found.items()):
        joined = entry["joined"]
        for key in PREDICTORS[:3]:
            which = np.clip((joined[key] * ECE_BINS).astype(int), 0, ECE_BINS - 1)
            count = np.bincount(which, minlength=ECE_BINS)
            seen = count > 0
            rate = np.bincount(which, weights=joined["measured"], minlength=ECE_BINS)[seen] / count[seen]
            mean_p = np.bincount(which, weights=joined[key], minlength=ECE_BINS)[seen] / count[seen]
            ax.plot(mean_p, rate, marker="o", label=f"{key} (ECE {entry['scores'][key]['ece']:.3f})")
        ax.plot(edges, edges, color="grey", linestyle=":")
        ax.set_title(f"{name}: {entry['scores']['model']['n']} held-out poses", fontsize=9)
        ax.set_xlabel("predicted P(not traversable)")
        ax.set_ylabel("observed share not traversable")
        ax.legend(fontsize=7)
    return render.save(fig, path)
