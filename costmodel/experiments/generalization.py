"""The generalization protocol: leave-terrain-out cross-validation, nested, for every robot.

``terrex experiment generalization`` asks of every cost model what a user asks of it: how good
are its costs on terrain it never saw? A **group** is a terrain: a heightmap of the public
Pioneer runs (all runs on it), a terrain seed of the simulated Scarab II and Spot runs (pools
of fresh terrains with several runs each, seeds no other protocol and no design study used).

For each data set and cost method, the terrains are dealt into **outer folds**; each outer
fold's terrains are held out while everything is learnt from the others:

1. **Settings by inner cross-validation** (nested): the training terrains are dealt into
   inner folds; every candidate recipe of the data set (``Dataset.candidates``) trains on the
   other inner folds and predicts each inner fold; the candidate with the lowest pooled inner
   RMSE is chosen.
   The outer fold's terrains take no part.
2. **The model**: an ensemble of ``members`` trainings of the chosen recipe on all training
   terrains (member ``k`` with seed ``k``: its own initialisation and validation terrains,
   ``costmodel.model.ensemble``), scored at every pose of the held-out terrains — the members'
   mean is the model's cost, with σ (``costmodel.model.ensemble.sigma``).
3. **Beside it**: the constant predictor (the training poses' mean cost) and the fitted
   linear geometric baseline (``costmodel.experiments.geometric``, least squares on the
   training terrains' poses).

Scores pool every held-out pose over the outer folds (each predicted once, by models that
never saw its terrain): RMSE, ratio to the constant's RMSE, Spearman correlation and, for the
Pioneer, the AUC against the source paper's traversability label (``pioneer.pose_labels``);
the single training run (member 0) per fold against the constant; the share of poses within
±2σ. ``--json`` prints ``{"pioneer": {"velocity": {"model": {...}, "constant": {...},
"linear_geometric": {...}}, ...}, "scarab2": {...}, "spot": {...}}``.

This module holds the protocol's data sets, sizes and folds; ``generalization_run`` runs it
(:func:`~costmodel.experiments.generalization_run.run_generalization`), ``generalization_report``
scores and writes it.
"""

from __future__ import annotations

import json
from dataclasses import dataclass, field, replace
from pathlib import Path

import numpy as np

from costmodel.core.traversability import TRAVERSABLE
from costmodel.experiments.pools import PoolSpec
from costmodel.experiments.tasks import load_predictions, task_key

PIONEER = "pioneer"


@dataclass(frozen=True)
class Candidate:
    """A recipe the inner cross-validation may choose: a name and ``costmodel.train`` options
    over the default recipe."""

    name: str
    options: dict = field(default_factory=dict, hash=False)
    regressor_only: bool = False   # a cost regressor's architecture: not a candidate for the traversable label


SMALL = {"conv1": 16, "conv2": 32, "dense": 16, "dropout": 0.3}
# The heading-aware network on the map's grid (costmodel.model.fourier), the robot's design
# (window: footprint + 2 × reach); named by id so that this module loads no torch
FOURIER = Candidate("fourier", {"architecture_id": "terrex-fourier-v1", "window_frame": "map", "window_ahead": 0})
# Spot's angle default (costmodel.learn.recipe.DEFAULT_ARCHITECTURES): the thesis network over a
# heading-aware linear fit; a regressor, so not among the traversability classifier's candidates
RESIDUAL = Candidate("residual", {"architecture_id": "terrex-residual-v1", "window_frame": "map", "window_ahead": 0},
                     regressor_only=True)
# The recipes the inner cross-validation chooses between, per robot, over the default recipe
# (docs/model.md "Generalization" says which data informed these lists): the thesis's
# map-frame window, or the robot's own frame — Scarab II looking 2 cells (0.15 m) ahead, Spot
# centred (its cost is the feet under it), the Pioneer a 1.2 m window whose centre lies
# 0.375 m ahead (from 0.225 m behind the robot's centre to 0.975 m ahead of it), with the
# smaller network its 15 × 15 corners can afford — or the heading-aware network, every robot's
# third candidate (the default architecture where cross-validation does not measure it worse),
# and each robot's default architecture where it is none of these (Spot's residual regressor).
SCARAB_CANDIDATES = (
    Candidate("map", {}),
    Candidate("robot-ahead2", {"window_frame": "robot", "window_ahead": 2}),
    FOURIER,
)
SPOT_CANDIDATES = (
    Candidate("map", {}),
    Candidate("robot", {"window_frame": "robot", "window_ahead": 0}),
    FOURIER,
    RESIDUAL,
)
PIONEER_CANDIDATES = (
    Candidate("map", {}),
    Candidate("robot16-ahead5-small", {"weight_decay": 1e-3, "architecture": SMALL, "window": 16,
                                        "window_frame": "robot", "window_ahead": 5}),
    FOURIER,
)


@dataclass(frozen=True)
class Dataset:
    """Runs of one robot grouped by terrain: the public Pioneer runs (``pool`` None) or a
    simulated pool; ``outer_folds`` None: one fold per terrain."""

    name: str
    robot: str
    costs: tuple[str, ...]
    pool: PoolSpec | None
    outer_folds: int | None
    channels: tuple[str, ...] = ("elevation",)
    candidates: tuple[Candidate, ...] = SCARAB_CANDIDATES

    def candidates_for(self, cost: str) -> tuple[Candidate, ...]:
        """The candidates of ``cost``: every one for a cost regressor, the classifiers for the
        traversable label."""
        return tuple(c for c in self.candidates if cost != TRAVERSABLE or not c.regressor_only)


# The heightmaps of the shared Pioneer data (../shared/data/chavez2018): reduced runs of the
# protocol take the first few runs of each (:func:`first_pioneer_runs`)
PIONEER_AREAS = ("bars1", "bars3", "bumps1", "bumps2", "custom1", "holes1", "rails1", "rails2", "slope_rocks1",
                 "steps1", "steps2")


def first_pioneer_runs(per_area: int) -> tuple[str, ...]:
    """The run file stems of the first ``per_area`` training runs of every Pioneer heightmap
    (:attr:`Sizes.pioneer_runs`)."""
    return tuple(f"{area}_training_{k}" for area in PIONEER_AREAS for k in range(1, per_area + 1))


@dataclass(frozen=True)
class Sizes:
    """What differs between the full protocol, ``--quick`` and ``--smoke``."""

    datasets: tuple[Dataset, ...]
    inner_folds: int
    members: int
    epochs: int
    patience: int
    pioneer_runs: tuple[str, ...] | None = None   # run file stems (None: all)


FULL = Sizes(
    datasets=(
        Dataset(PIONEER, "pioneer3at", ("velocity", "slope", "difference", TRAVERSABLE), None, 6,
                candidates=PIONEER_CANDIDATES),
        Dataset("scarab2", "scarab2", ("velocity", "slope", "difference", TRAVERSABLE),
                PoolSpec("scarab2", seed=11, runs=48, duration_s=60.0, size_m=16.0, runs_per_terrain=2), 4,
                ("elevation", "a", "b")),
        Dataset("spot", "spot", ("angle", TRAVERSABLE),
                PoolSpec("spot", seed=12, runs=32, duration_s=45.0, size_m=16.0, runs_per_terrain=2), 4,
                candidates=SPOT_CANDIDATES),
    ),
    inner_folds=2, members=3, epochs=150, patience=10)
QUICK = Sizes(
    datasets=(
        # the heading-aware candidate in Scarab II's rows only: a quick run stays quick
        Dataset(PIONEER, "pioneer3at", ("velocity", TRAVERSABLE), None, None, candidates=PIONEER_CANDIDATES[:2]),
        Dataset("scarab2", "scarab2", ("velocity", TRAVERSABLE),
                PoolSpec("scarab2", seed=11, runs=8, duration_s=20.0, size_m=8.0, runs_per_terrain=2), 2,
                ("elevation", "a", "b")),
        Dataset("spot", "spot", ("angle",),
                PoolSpec("spot", seed=12, runs=8, duration_s=20.0, size_m=8.0, runs_per_terrain=2), 2,
                candidates=SPOT_CANDIDATES[:2]),
    ),
    inner_folds=2, members=2, epochs=6, patience=3,
    pioneer_runs=tuple(f"{area}_training_{k}" for area in ("custom1", "rails2", "steps2") for k in (2, 3)))


# Every step of the quick protocol (its data sets, costs, candidates, folds and members) at the
# least training: 2 epochs (the test suite's size, or a check of an install).
SMOKE = replace(QUICK, epochs=2, patience=2)
PRESETS = {"full": FULL, "quick": QUICK, "smoke": SMOKE}


def sizes(preset: str) -> Sizes:
    """The sizes of ``preset`` (a name of :data:`PRESETS`)."""
    from costmodel.core.errors import TerrexError

    if preset not in PRESETS:
        raise TerrexError(f"unknown preset {preset!r} (known: {', '.join(PRESETS)})")
    return PRESETS[preset]


# --- folds -------------------------------------------------------------------------------------

def terrain_folds(terrains: list[str], count: int | None, seed: int) -> list[list[str]]:
    """The terrains dealt into ``count`` folds (None, or as many as there are terrains: one
    fold per terrain, in sorted order); otherwise shuffled with ``seed`` and dealt in turn."""
    names = sorted(set(terrains))
    if count is None or count >= len(names):
        return [[name] for name in names]
    order = np.random.default_rng(seed).permutation(len(names))
    return [sorted(names[i] for i in order[k::count]) for k in range(count)]


# --- one training ------------------------------------------------------------------------------

def training_spec(*, dataset: Dataset, cost: str, runs: list[str], predict: list[str], seed: int,
                  candidate: Candidate, epochs: int, patience: int) -> dict:
    """The task spec of one training (paths relative to the cache)."""
    return {"kind": "generalization", "robot": dataset.robot, "cost": cost, "channels": list(dataset.channels),
            "runs": runs, "predict": predict, "seed": seed, "epochs": epochs,
            "options": {"patience": patience, **candidate.options}}


# --- the plan ----------------------------------------------------------------------------------

@dataclass
class Fold:
    """One outer fold of one data set and cost: its runs (cache-relative paths), the inner
    tasks by candidate (one key per inner fold), the chosen candidate and the members' keys."""

    dataset: Dataset
    cost: str
    index: int
    test_terrains: list[str]
    train_runs: list[str]
    test_runs: list[str]
    inner: dict[str, list[str]] = field(default_factory=dict)
    inner_validation: list[list[str]] = field(default_factory=list)
    chosen: str | None = None
    inner_rmse: dict[str, float] = field(default_factory=dict)
    members: list[str] = field(default_factory=list)


def plan_folds(datasets: dict[Dataset, list[Path]], terrains: dict[Path, str], size: Sizes,
               cache: Path) -> tuple[list[Fold], dict[str, dict]]:
    """The outer folds of every data set and cost, and the inner tasks (key → spec)."""
    tasks: dict[str, dict] = {}
    folds: list[Fold] = []

    def rel(paths: list[Path]) -> list[str]:
        return [str(Path(p).relative_to(cache)) for p in paths]

    for dataset, paths in datasets.items():
        groups = terrain_folds([terrains[p] for p in paths], dataset.outer_folds, seed=0)
        for cost in dataset.costs:
            for index, test_terrains in enumerate(groups):
                train_paths = [p for p in paths if terrains[p] not in test_terrains]
                test_paths = [p for p in paths if terrains[p] in test_terrains]
                fold = Fold(dataset, cost, index, test_terrains, rel(train_paths), rel(test_paths))
                if len(dataset.candidates_for(cost)) > 1:
                    inner = terrain_folds([terrains[p] for p in train_paths], size.inner_folds, seed=index + 1)
                    for held in inner:
                        fit = [p for p in train_paths if terrains[p] not in held]
                        check = [p for p in train_paths if terrains[p] in held]
                        fold.inner_validation.append(rel(check))
                        for candidate in dataset.candidates_for(cost):
                            spec = training_spec(dataset=dataset, cost=cost, runs=rel(fit), predict=rel(check),
                                                 seed=0, candidate=candidate, epochs=size.epochs,
                                                 patience=size.patience)
                            key = task_key(spec)
                            tasks[key] = spec
                            fold.inner.setdefault(candidate.name, []).append(key)
                folds.append(fold)
    return folds, tasks


def choose(fold: Fold, cache: Path, measured: dict[str, np.ndarray]) -> None:
    """The candidate with the lowest RMSE over the inner validation poses every candidate
    scores (the first of equals), from the inner tasks' predictions. Candidates of different
    windows score different poses (a wider window leaves more of the border out): each is
    judged on the same poses, those all of them score."""
    candidates = fold.dataset.candidates_for(fold.cost)
    if not fold.inner:
        fold.chosen = candidates[0].name
        return
    predicted = {c.name: [load_predictions(cache, key) for key in fold.inner[c.name]] for c in candidates}
    errors: dict[str, list[np.ndarray]] = {c.name: [] for c in candidates}
    for inner, check in enumerate(fold.inner_validation):
        for path in check:
            y = measured[path]
            costs = {name: found[inner][Path(path).stem] for name, found in predicted.items()}
            keep = np.isfinite(y) & ((y > 0) | (fold.cost == TRAVERSABLE))
            keep &= np.logical_and.reduce([np.isfinite(p) for p in costs.values()])
            for name, p in costs.items():
                errors[name].append((p[keep] - y[keep]) ** 2)
    for name, parts in errors.items():
        fold.inner_rmse[name] = float(np.sqrt(np.mean(np.concatenate(parts))))
    fold.chosen = min(candidates, key=lambda c: (fold.inner_rmse[c.name], candidates.index(c))).name


def member_tasks(folds: list[Fold], size: Sizes) -> dict[str, dict]:
    """The members of every fold's model, of its chosen candidate (key → spec)."""
    tasks: dict[str, dict] = {}
    for fold in folds:
        by_name = {c.name: c for c in fold.dataset.candidates_for(fold.cost)}
        fold.members = []
        for member in range(size.members):
            spec = training_spec(dataset=fold.dataset, cost=fold.cost, runs=fold.train_runs, predict=fold.test_runs,
                                 seed=member, candidate=by_name[fold.chosen], epochs=size.epochs,
                                 patience=size.patience)
            key = task_key(spec)
            tasks[key] = spec
            fold.members.append(key)
    return tasks


# --- answers ------------------------------------------------------------------------------------

def summary_line(found: dict) -> dict:
    """The ``--json`` line: per data set and cost, the scores of model, constant and linear."""
    return {name: {cost: {predictor: scores for predictor, scores in entry["scores"].items()}
                   for cost, entry in costs.items()} for name, costs in found.items()}


def _json(value):
    if isinstance(value, np.generic):
        return value.item()
    raise TypeError(f"not JSON serialisable: {type(value).__name__}")


def write_json(path: Path, obj: dict) -> None:
    path.write_text(json.dumps(obj, indent=1, default=_json) + "\n")
