"""The default ``p_max`` of bench/paths.py's ``learned_pmax``, chosen per robot on its training
terrains only (bench/stuck_paths.py's docstring says why and how): cross-fitted classifiers
give P on training terrain seeds they never saw, and the ``p_max`` of
:data:`~bench.stuck_paths.P_MAX_GRID` with the fewest failed pairs is kept: a pair a stuck-free
path connects refused, or a constrained path stuck.

The cross-fitting has :data:`FOLDS` folds: each classifier is trained on 4 of 5 parts of the
runs, close to the bench's planning classifier (all of them). Two halves (rounds 3–9) gave
classifiers on half the data whose P was far more alarmed than the planning one's (a median P
of 0.34 on stuck cells against 0.071, docs/results/traversable/stuck_reading.py): the rule
chose a p_max for a level of P the bench never planned with."""

from __future__ import annotations

import json
import time
from collections.abc import Callable
from functools import partial
from pathlib import Path

import numpy as np

from bench.pairs import bench_pairs
from bench.stuck_paths import P_MAX_GRID, cached_classifier, classifier_key, p_stuck_layer, plan_constrained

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
    """Per ``p_max`` of the grid, on the terrain of ``seed`` at the bench's size: the pairs
    (the bench's rule), those refused, those refused wrongly (a stuck-free path connects them)
    and those whose constrained shortest path is stuck."""
    from bench.pairs import path_stuck

    stuck, p_stuck, pairs, ones = training_terrain(classifier, robot, seed, settings, observe)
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
    totals = {p: {"pairs": 0, "refused": 0, "wrong_refusals": 0, "stuck": 0} for p in P_MAX_GRID}
    for classifier, seed in cross_fitted_classifiers(settings, robot, runs, seeds, cache, log):
        for p_max, entry in terrain_counts(classifier, robot, seed, settings, observe).items():
            for key, value in entry.items():
                totals[p_max][key] += value
        if visit is not None:
            visit(classifier, seed)
    return totals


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


def choose_p_max(settings, robot: str, runs_of: Callable[[], list], seeds: list[int], cache: Path | None,
                 observe: Callable, log: Callable[[str], None]) -> dict:
    """``robot``'s p_max (module docstring) from its training runs ``runs_of()`` (run i on terrain
    seed ``seeds[i]``; ``observe(terrain, robot, seed)``: the bench's observed map), with the
    counts per p_max that decided it; cached beside the classifiers."""
    def choose() -> dict:
        totals = cross_fitted_counts(settings, robot, runs_of(), seeds, observe, cache=cache, log=log)
        return {"p_max": pick(totals), "counts": {str(p): totals[p] for p in P_MAX_GRID},
                "rule": "p_max of the grid with the fewest pairs failed (refused though a stuck-free path connects "
                        "them, or the constrained shortest path stuck; ties: the largest), on training terrain "
                        f"seeds unseen by a classifier of the other {FOLDS - 1} of {FOLDS} parts of the training runs",
                "folds": FOLDS}

    file = None if cache is None else cache / f"{robot}-p_max-{classifier_key(settings, robot)}-{settings.size_m:g}-k{FOLDS}.json"
    return cached_choice(file, choose, lambda chosen: f"{robot}: p_max {chosen['p_max']} chosen on the training "
                                                      f"terrains ({chosen['seconds']:.0f} s)", log)
