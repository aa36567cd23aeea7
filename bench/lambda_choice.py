"""λ of bench/paths.py's ``learned_lambda`` (the learned plan priced by the expected failure cost
``cost + λ·P/(1 − P)``, planner/failure.py), chosen per robot on the training terrains only, as
bench/p_max_choice.py chooses p_max: the same cross-fitted classifiers (each scoring the
training terrain seeds of the fold its runs leave out, the same stored classifiers, observed as the bench observes its
terrains), the bench's pairs there and, as there, **unit costs** (the shortest path): a truth per
training terrain would cost minutes of Monte-Carlo crossings each, and the choice is of the
price's weight against a path's length.

λ is a factor of the planned costmap's median (``bench.stuck_paths.failure_lambda``: on unit
costs the factor itself), so one factor means the same on any costmap's scale. Each pair is
planned at every factor of :data:`FACTOR_GRID`: its regret is its length over the shortest
path's, less 1, and it fails when it crosses a stuck (bin, cell) of ``stuck_mask``. The rule: of
the factors whose median regret over the pairs is within :data:`REGRET_BUDGET` (the issue's
"within 1 percentage point"), the one with the fewest stuck paths (ties: the smallest factor,
the least price); a pair a factor refuses (P = 1 on every route) counts as stuck for it."""

from __future__ import annotations

from collections.abc import Callable
from pathlib import Path

import numpy as np

import planner
from bench.p_max_choice import FOLDS, OBJECTIVE, cached_choice, cross_fitted_classifiers, training_terrain
from bench.pairs import path_stuck
from bench.stuck_paths import classifier_key, failure_lambda, plan_constrained

FACTOR_GRID = (0.0, 0.3, 1.0, 3.0, 10.0, 30.0, 100.0)
REGRET_BUDGET = 0.01


def terrain_outcomes(classifier, robot: str, seed: int, settings, observe: Callable) -> dict[float, dict]:
    """Per factor of the grid, on the training terrain of ``seed`` at the bench's size: each
    pair's regret in length (None: refused) and whether its path is stuck."""
    stuck, p_stuck, pairs, ones = training_terrain(classifier, robot, seed, settings, observe)
    out: dict[float, dict] = {factor: {"regret": [], "stuck": []} for factor in FACTOR_GRID}
    for start, goal in pairs:
        best = planner.path_cost(ones, planner.plan(ones, start, goal, objective=OBJECTIVE).cells, OBJECTIVE)
        for factor in FACTOR_GRID:
            cells = plan_constrained(ones, p_stuck, start, goal, OBJECTIVE, p_max=None,
                                     failure_cost=failure_lambda(ones, factor))
            entry = out[factor]
            entry["regret"].append(None if cells is None else planner.path_cost(ones, cells, OBJECTIVE) / best - 1.0)
            entry["stuck"].append(True if cells is None else path_stuck(stuck, cells))
    return out


def pick(counts: dict[float, dict]) -> float:
    """The factor of the fewest stuck pairs among those within the regret budget (ties: the
    smallest); 0 (no price) when none is."""
    within = [f for f in FACTOR_GRID if counts[f]["regret_median"] is not None
              and counts[f]["regret_median"] <= REGRET_BUDGET]
    return min(within, key=lambda f: (counts[f]["stuck"], f)) if within else 0.0


def summarise(outcomes: dict[float, dict]) -> dict[float, dict]:
    """Per factor: pairs, refused, stuck (refusals included) and the median regret of the planned."""
    counts = {}
    for factor, entry in outcomes.items():
        regret = [r for r in entry["regret"] if r is not None]
        counts[factor] = {"pairs": len(entry["stuck"]), "refused": len(entry["regret"]) - len(regret),
                          "stuck": int(sum(entry["stuck"])),
                          "regret_median": float(np.median(regret)) if regret else None}
    return counts


def choose_lambda(settings, robot: str, runs_of: Callable[[], list], seeds: list[int],
                  cache: Path | None, observe: Callable, log: Callable[[str], None]) -> dict:
    """``robot``'s λ factor (module docstring) from its training runs ``runs_of()`` (run i on
    terrain seed ``seeds[i]``; ``observe``: the bench's observed map), with the counts per factor
    that decided it; cached beside the classifiers."""
    def choose() -> dict:
        outcomes: dict[float, dict] = {factor: {"regret": [], "stuck": []} for factor in FACTOR_GRID}
        for classifier, seed in cross_fitted_classifiers(settings, robot, runs_of(), seeds, cache, log):
            for factor, entry in terrain_outcomes(classifier, robot, seed, settings, observe).items():
                for key, values in entry.items():
                    outcomes[factor][key] += values
        counts = summarise(outcomes)
        return {"factor": pick(counts), "counts": {str(f): counts[f] for f in FACTOR_GRID},
                "rule": f"λ = factor × the planned costmap's median; the factor with the fewest stuck pairs among "
                        f"those whose median regret is within {REGRET_BUDGET} (unit costs: in length; ties: the "
                        f"smallest), on training terrain seeds unseen by a classifier of the other {FOLDS - 1} of "
                        f"{FOLDS} parts of the training runs", "folds": FOLDS}

    name = f"{robot}-lambda-{classifier_key(settings, robot)}-{settings.size_m:g}-k{FOLDS}.json"
    file = None if cache is None else cache / name
    return cached_choice(file, choose, lambda chosen: f"{robot}: λ factor {chosen['factor']} chosen on the "
                                                      f"training terrains ({chosen['seconds']:.0f} s)", log)
