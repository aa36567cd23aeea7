"""λ of bench/paths.py's ``learned_lambda`` (the learned plan priced by the expected failure cost
``cost + λ·P/(1 − P)``, planner/failure.py), chosen per robot on training terrain only, beside
bench/p_max_choice.py's p_max and on the same terrains (bench/held_out_choice.py: the planning
classifier's P on held-out terrains of the training family, observed as the bench observes its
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

import numpy as np

import planner
from bench.p_max_choice import OBJECTIVE, training_terrain
from bench.pairs import path_stuck
from bench.stuck_paths import failure_lambda, plan_constrained

FACTOR_GRID = (0.0, 0.3, 1.0, 3.0, 10.0, 30.0, 100.0)
REGRET_BUDGET = 0.01


def terrain_outcomes(classifier, robot: str, seed: int, settings, observe: Callable) -> dict[float, dict]:
    """:func:`outcomes_on` the training terrain of ``seed`` (``training_terrain``)."""
    return outcomes_on(training_terrain(classifier, robot, seed, settings, observe))


def outcomes_on(terrain: tuple) -> dict[float, dict]:
    """Per factor of the grid, on ``terrain`` (bench/p_max_choice.py's ``training_terrain``
    tuple): each pair's regret in length (None: refused) and whether its path is stuck."""
    stuck, p_stuck, pairs, ones = terrain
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


def pooled(parts: list[dict[float, dict]]) -> dict[float, dict]:
    """The per-factor outcomes of several terrains, their pairs' lists joined."""
    return {factor: {key: [value for part in parts for value in part[factor][key]] for key in ("regret", "stuck")}
            for factor in FACTOR_GRID}
