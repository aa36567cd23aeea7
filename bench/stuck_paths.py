"""The chance-constrained learned plan of bench/paths.py, ``learned_pmax``: the learned costmap
planned with a ``p_max`` on the ``p_stuck`` layer of a traversability classifier
(``costmodel.train(..., cost="traversable")``, ``costmodel.learn.classify``: one model, the
default recipe with the robot's window of :data:`CLASSIFIER_RECIPES`, on the same training runs
as the learned cost models), on the same pairs.

A pair the constrained planner refuses as infeasible (``planner.PlanningError``: no path keeps
every step's P(stuck) ≤ p_max, or the start or goal is blocked) is counted apart, in
``refused_fraction``, and checked against the oracle's path on the same pair
(``refused_where_oracle_stuck``: how many of the refused pairs the oracle's path is stuck on —
a refusal is right only there). ``stuck_fraction`` and the regrets of ``learned_pmax`` are over
the pairs it planned; ``learned_regret_median_same_pairs`` is the unconstrained learned plan's
median regret on those same pairs.

**p_max is chosen per robot on training terrain only** (bench/held_out_choice.py), never on
the test terrains: the planning classifier itself gives P on held-out terrains of the training
family (no training run's terrain; at the bench's size, observed as the bench observes its
terrains), and the bench's rule picks start/goal pairs there. A refusal of a pair
that some path avoiding every stuck cell (``stuck_mask``, per heading bin) connects is *wrong*;
a constrained shortest path that crosses a stuck cell fails too. The chosen ``p_max`` is the one
of :data:`P_MAX_GRID` with the fewest failures of either kind (ties: the largest, the least
constraint). Round 3's rule (the smallest without a wrong refusal, on a grid from 0.5) counted
refusals only, and chose 0.8, where the constraint changed no test path: the classifier's P on
stuck cells is low (a median of 0.072 on the test terrains, docs/results.md "Round 4"), since the
label it is calibrated to is mostly slow turns and short stalls on ground the robot does cross,
while ``stuck_mask``'s cells are ground the training runs seldom stand on; so the grid reaches
down to 0.05.
"""

from __future__ import annotations

import hashlib
import json
import time
from dataclasses import dataclass, field
from functools import partial
from pathlib import Path
from typing import Callable

import numpy as np

import planner
from bench.pairs import path_stuck

P_MAX = 0.5            # without a choice: with a calibrated P, a step more likely to fail than not
P_MAX_GRID = (0.05, 0.1, 0.2, 0.3, 0.5, 0.6, 0.7, 0.8, 0.9, 0.95)
NAME = "learned_pmax"
PRICED = "learned_lambda"   # the learned plan priced by the expected failure cost λ·P/(1 − P)
# The classifier's window per robot over the default recipe: the candidate the traversability
# label's inner cross-validation chose most often on the generalization pools' training terrains
# (docs/results.md "Round 3": Scarab II robot-frame 4 cells ahead in 2 of 4 outer folds, 2 ahead
# and the heading-aware network in 1 each); pools whose terrain seeds the bench never uses.
CLASSIFIER_RECIPES = {"scarab2": {"window_frame": "robot", "window_ahead": 4, "average_cells": True}}


def train_classifiers(settings, robots: list[str], runs_of: Callable[[str], list], cache: Path | None,
                      log: Callable[[str], None]) -> dict:
    """``{robot: (classifier, seconds)}``: a traversability classifier per robot on
    ``runs_of(robot)`` (bench/paths.py's training runs), trained or loaded from ``cache`` (seconds
    None) under a digest of the training code, the classifier's code and the runs' settings."""
    return {robot: cached_classifier(settings, robot, partial(runs_of, robot), cache, log) for robot in robots}


def cached_classifier(settings, robot: str, runs_of: Callable[[], list], cache: Path | None,
                      log: Callable[[str], None], part: str = "") -> tuple[object, float | None]:
    """``(classifier, seconds)``: ``robot``'s traversability classifier on ``runs_of()``, loaded
    from ``cache`` (seconds None) or trained and stored there; ``part`` names a subset of the
    bench's training runs (e.g. a cross-fitting fold's, bench/p_max_choice.py) in the folder."""
    import costmodel
    from costmodel.core.traversability import TRAVERSABLE

    name = f"{robot}-{TRAVERSABLE}-{classifier_key(settings, robot)}{part}"
    folder = None if cache is None else cache / name
    if folder is not None and (folder / "card.json").exists():
        log(f"loaded the {robot} traversability classifier from {folder}")
        return costmodel.load_model(folder), None
    began = time.perf_counter()
    model = costmodel.train(runs_of(), robot=robot, cost=TRAVERSABLE, **classifier_options(settings, robot))
    seconds = time.perf_counter() - began
    log(f"trained the {robot} traversability classifier {name} in {seconds:.0f} s")
    if folder is not None:
        model.save(folder)
    return model, seconds


def classifier_options(settings, robot: str) -> dict:
    """The options of ``robot``'s classifier: bench/paths.py's ``settings.train_options`` and
    the robot's :data:`CLASSIFIER_RECIPES`."""
    return {**settings.train_options, **CLASSIFIER_RECIPES.get(robot, {})}


def classifier_key(settings, robot: str) -> str:
    """12 hex digits naming ``robot``'s classifier of bench/paths.py's ``settings``: the training
    and classifier code, the recipe's overrides and the training runs."""
    from costmodel.learn.provenance import PACKAGE, source_digest, training_digest

    code = training_digest() + source_digest([PACKAGE / "learn/classify.py", PACKAGE / "core/traversability.py"])
    recipe = json.dumps({"code": code, "robot": robot, "overrides": classifier_options(settings, robot),
                         "runs": [settings.train_runs, settings.train_duration_s]}, sort_keys=True, default=str)
    return hashlib.sha256(recipe.encode()).hexdigest()[:12]


def p_stuck_layer(classifier, observed) -> np.ndarray:
    """The classifier's P(not traversable) on the observed map (its planning costmap's mean)."""
    from costmodel.model.costmaps import planning_costmap

    return planning_costmap(classifier, observed).mean


def plan_constrained(costs: np.ndarray, p_stuck: np.ndarray, start, goal, objective: str,
                     p_max: float | None = P_MAX, failure_cost: float = 0.0):
    """The cells of the plan on ``costs`` under ``p_max`` (None: no constraint) and the
    expected failure cost ``failure_cost`` (λ, planner/failure.py), or None when the planner
    refuses the pair as infeasible. A heading-free layer is given every heading bin of an
    oriented costmap (the planner's rule), a heading-free costmap every bin of an oriented
    layer, and an oriented layer of more bins is read on the costmap's (:func:`on_bins`)."""
    if p_stuck.ndim == 3 and p_stuck.shape[0] > 1 and (costs.ndim == 2 or costs.shape[0] == 1):
        # a map-frame cost model's costmap is [1, H, W] (or [H, W]): the same cost in every bin
        costs = np.broadcast_to(costs.reshape(costs.shape[-2:]), p_stuck.shape)
    elif p_stuck.ndim == 3 and costs.ndim == 3:
        p_stuck = on_bins(p_stuck, costs.shape[0])     # e.g. a 16-bin classifier on the truth's 8 bins
    try:
        path = planner.plan(costs, start, goal, objective=objective, p_stuck=p_stuck, p_max=p_max,
                            failure_cost=failure_cost)
    except planner.PlanningError as exc:
        if "infeasible" not in str(exc):
            raise
        return None
    return path.cells if path.found else None


def on_bins(p_stuck: np.ndarray, bins: int) -> np.ndarray:
    """``p_stuck`` ``[K, H, W]`` read on a costmap of ``bins`` heading bins (K a multiple of
    ``bins``): every (K / bins)-th bin, the ones centred on the costmap's (a grid move reads the
    same bin either way); a heading-free layer as it is."""
    if p_stuck.ndim == 2 or p_stuck.shape[0] in (1, bins):
        return p_stuck
    if p_stuck.shape[0] % bins:
        raise ValueError(f"a p_stuck of {p_stuck.shape[0]} heading bins cannot be read on {bins}")
    return p_stuck[::p_stuck.shape[0] // bins]


def failure_lambda(costs: np.ndarray, factor: float) -> float:
    """λ of the priced plan on ``costs``: ``factor`` times the median of the costmap's finite
    entries, so that one factor (chosen on training terrain, bench/lambda_choice.py) means the
    same on the truth and on a learned costmap of another scale."""
    finite = costs[np.isfinite(costs)]
    return float(factor * np.median(finite)) if finite.size else 0.0


@dataclass
class ConstrainedRecords:
    """Per case: the regrets and stuck flags of an entry's planned pairs (``name``:
    ``learned_pmax``, or :data:`PRICED` for the learned plan priced by ``λ·P/(1 − P)``), the
    learned plan's regret on the same pairs, and the refused pairs' oracle stuck flags; per robot
    the setting its plans used (``option``: its p_max, default :data:`P_MAX`, or λ's factor)."""

    setting: dict = field(default_factory=dict)   # robot → the entry's option value (its p_max, or λ's factor)
    name: str = NAME
    option: str = "p_max"
    regret: dict = field(default_factory=dict)
    stuck: dict = field(default_factory=dict)
    learned_regret: dict = field(default_factory=dict)
    refused_oracle_stuck: dict = field(default_factory=dict)

    def add(self, case, cells, truth: np.ndarray, stuck: np.ndarray, oracle_cells, learned_cells,
            objective: str) -> None:
        """One pair of ``case``: ``cells`` the constrained plan (None: refused), judged on
        ``truth`` and ``stuck`` beside the oracle's and the learned plan's cells."""
        for part in (self.regret, self.stuck, self.learned_regret, self.refused_oracle_stuck):
            part.setdefault(case, [])
        if cells is None:
            self.refused_oracle_stuck[case].append(path_stuck(stuck, oracle_cells))
            return
        best = planner.path_cost(truth, oracle_cells, objective)
        self.regret[case].append(planner.path_cost(truth, cells, objective) / best - 1.0)
        self.stuck[case].append(path_stuck(stuck, cells))
        if learned_cells is not None:
            self.learned_regret[case].append(planner.path_cost(truth, learned_cells, objective) / best - 1.0)

    def extend(self, other: ConstrainedRecords) -> None:
        """Append ``other``'s pairs (the same entry's, on other terrains) to these."""
        for mine, theirs in ((self.regret, other.regret), (self.stuck, other.stuck),
                             (self.learned_regret, other.learned_regret),
                             (self.refused_oracle_stuck, other.refused_oracle_stuck)):
            for case, values in theirs.items():
                mine.setdefault(case, []).extend(values)

    def figures(self, cases: list | None = None) -> dict:
        """The figures over ``cases`` (default every one)."""
        cases = list(self.regret) if cases is None else cases

        def pooled(part: dict) -> list:
            return [value for case in cases for value in part.get(case, [])]

        def median(values: list) -> float | None:
            return float(np.median(values)) if values else None

        regret, refused = pooled(self.regret), pooled(self.refused_oracle_stuck)
        planned = len(regret) + len(refused)
        robots = sorted({robot for robot, _ in cases})
        return {self.option: {robot: self.setting.get(robot, P_MAX) for robot in robots}, "pairs": planned,
                "stuck_fraction": float(np.mean(pooled(self.stuck))) if regret else None,
                "regret_median": median(regret),
                "regret_p90": float(np.percentile(regret, 90)) if regret else None,
                "learned_regret_median_same_pairs": median(pooled(self.learned_regret)),
                "refused_fraction": len(refused) / planned if planned else None,
                "refused": len(refused), "refused_where_oracle_stuck": int(sum(refused))}

    def merge_into(self, result: dict) -> None:
        """Put the figures into bench/paths.py's result: the entry's ``name`` in its
        ``stuck_fraction``, ``regret_median``, ``regret_p90`` and ``refused_fraction``, the whole
        of them under ``name``, and per case."""
        pooled = self.figures()
        for key in ("stuck_fraction", "regret_median", "regret_p90"):
            result[key][self.name] = pooled[key]
        result.setdefault("refused_fraction", {})[self.name] = pooled["refused_fraction"]
        result[self.name] = pooled
        for entry in result["cases"]:
            figures = self.figures([(entry["robot"], entry["cost"])])
            for key in ("stuck_fraction", "regret_median", "regret_p90"):
                entry[key][self.name] = figures[key]
            entry.setdefault("refused_fraction", {})[self.name] = figures["refused_fraction"]
            entry[self.name] = figures
