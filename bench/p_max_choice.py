"""The p_max rule of bench/paths.py's ``learned_pmax``, per robot on training terrain only: on
each terrain, per p_max of :data:`~bench.stuck_paths.P_MAX_GRID`, the bench's pairs, those
refused, those refused wrongly (a stuck-free path connects them) and those whose constrained
shortest path is stuck (:func:`counts_on`); :func:`pick` keeps the p_max with the fewest failed
pairs. Which classifier gives P and on which terrains is bench/held_out_choice.py's (round 11:
the planning classifier itself, on held-out terrains of the training family).

:func:`cross_fitted_classifiers` and :func:`cross_fitted_counts` are rounds 9–10's rule (each
training terrain scored by a classifier of the other :data:`FOLDS` − 1 parts of the runs), kept
for docs/results/traversable's scripts that reproduce its figures: its classifiers put P on stuck
cells at another level than the planning classifier (a median of 0.49 against 0.071,
docs/results/traversable/stuck_reading.py), so a p_max chosen with them was applied to a P it
was not chosen for."""

from __future__ import annotations

import json
import time
from collections.abc import Callable
from functools import partial
from pathlib import Path

import numpy as np

from bench.pairs import bench_pairs
from bench.stuck_paths import P_MAX_GRID, cached_classifier, p_stuck_layer, plan_constrained

FOLDS = 5            # the cross-fitting's parts of the training runs (run i in part i mod FOLDS)
OBJECTIVE = "cost_distance"


def connected_without_stuck(stuck: np.ndarray, start, goal) -> bool:
    """Whether a path from ``start`` to ``goal`` avoids every stuck (bin, cell) of ``stuck``
    ``[K, H, W]`` (the planner's per-step reading of an oriented layer)."""
    layer = stuck.astype(np.float64)
    return plan_constrained(np.ones(stuck.shape), layer, start, goal, OBJECTIVE, p_max=0.5) is not None


def pick(counts: dict[float, dict]) -> float:
    """The ``p_max`` with the fewest failures (wrong refusals + stuck paths); ties: the largest."""
    return min(P_MAX_GRID, key=lambda p: (counts[p]["wrong_refusals"] + counts[p]["stuck"], -p))


def training_terrain(classifier, robot: str, seed: int, settings, observe: Callable):
    """``(stuck, p_stuck, pairs, ones)`` of the training terrain of ``seed`` at the bench's size:
    its ``stuck_mask``, ``classifier``'s P on the map ``observe`` gives, the bench's pairs of
    cells with a finite P and no stuck bin, and unit costs (what the choices plan on)."""
    from costmodel.sim import generate_terrain, stuck_mask

    terrain = generate_terrain(seed, size_m=settings.size_m)
    stuck = stuck_mask(terrain, robot, settings.truth_headings)
    p_stuck = p_stuck_layer(classifier, observe(terrain, robot, seed))
    eligible = np.isfinite(p_stuck if p_stuck.ndim == 2 else p_stuck.min(axis=0)) & ~stuck.any(axis=0)
    return stuck, p_stuck, bench_pairs(eligible, terrain.map.resolution, settings, seed, robot), np.ones(terrain.map.shape)


def terrain_counts(classifier, robot: str, seed: int, settings, observe: Callable) -> dict[float, dict]:
    """:func:`counts_on` the training terrain of ``seed`` (:func:`training_terrain`)."""
    return counts_on(training_terrain(classifier, robot, seed, settings, observe))


def counts_on(terrain: tuple) -> dict[float, dict]:
    """Per ``p_max`` of the grid, on ``terrain`` (:func:`training_terrain`'s tuple): the pairs,
    those refused, those refused wrongly (a stuck-free path connects them) and those whose
    constrained shortest path is stuck."""
    from bench.pairs import path_stuck

    stuck, p_stuck, pairs, ones = terrain
    counts = {p: {"pairs": len(pairs), "refused": 0, "wrong_refusals": 0, "stuck": 0} for p in P_MAX_GRID}
    for start, goal in pairs:
        connected = connected_without_stuck(stuck, start, goal)
        for p_max in P_MAX_GRID:
            cells = plan_constrained(ones, p_stuck, start, goal, OBJECTIVE, p_max=p_max)
            entry = counts[p_max]
            if cells is None:
                entry["refused"] += 1
                entry["wrong_refusals"] += int(connected)
            else:
                entry["stuck"] += int(path_stuck(stuck, cells))
    return counts


def summed(parts: list[dict[float, dict]]) -> dict[float, dict]:
    """The per-p_max counts of several terrains added up."""
    totals = {p: {"pairs": 0, "refused": 0, "wrong_refusals": 0, "stuck": 0} for p in P_MAX_GRID}
    for part in parts:
        for p_max, entry in part.items():
            for key, value in entry.items():
                totals[p_max][key] += value
    return totals


def cross_fitted_classifiers(settings, robot: str, runs: list, seeds: list[int], cache: Path | None = None,
                             log: Callable[[str], None] = lambda text: None):
    """``(classifier, seed)`` for every training terrain seed (run i on terrain seed
    ``seeds[i]``), the classifier trained on the runs of the other :data:`FOLDS` − 1 parts: P on
    terrain it never saw (the cross-fitting of every choice made here and in
    bench/lambda_choice.py). With ``cache``, each fold's classifier is stored there (``runs``
    must then be bench/paths.py's training runs: the folder is named by their settings)."""
    for fold in range(min(FOLDS, len(seeds))):      # fewer runs than folds (tests): a fold per run
        fit = [run for i, run in enumerate(runs) if i % FOLDS != fold]
        classifier, _ = cached_classifier(settings, robot, partial(list, fit), cache, log,
                                          part=f"-fold{fold}of{FOLDS}")
        for seed in seeds[fold::FOLDS]:
            yield classifier, seed


def cross_fitted_counts(settings, robot: str, runs: list, seeds: list[int], observe: Callable,
                        visit: Callable | None = None, cache: Path | None = None,
                        log: Callable[[str], None] = lambda text: None) -> dict[float, dict]:
    """:func:`terrain_counts` summed over the training terrains, each scored by a classifier of
    the other parts of ``runs`` (:func:`cross_fitted_classifiers`, stored in ``cache``);
    ``visit(classifier, seed)``, when given, is called on each terrain too (e.g. to score the
    classifier's P there)."""
    parts = []
    for classifier, seed in cross_fitted_classifiers(settings, robot, runs, seeds, cache, log):
        parts.append(terrain_counts(classifier, robot, seed, settings, observe))
        if visit is not None:
            visit(classifier, seed)
    return summed(parts)


def cached_choice(file: Path | None, choose: Callable[[], dict], say: Callable[[dict], str],
                  log: Callable[[str], None]) -> dict:
    """The choice stored in ``file`` when it exists; else ``choose()`` with its ``seconds``,
    logged (``say(choice)``) and stored in ``file`` (None: not stored)."""
    if file is not None and file.exists():
        return json.loads(file.read_text())
    began = time.perf_counter()
    chosen = {**choose(), "seconds": round(time.perf_counter() - began, 1)}
    log(say(chosen))
    if file is not None:
        file.parent.mkdir(parents=True, exist_ok=True)
        file.write_text(json.dumps(chosen))
    return chosen
