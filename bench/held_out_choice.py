"""The p_max of bench/paths.py's ``learned_pmax`` and the λ factor of its ``learned_lambda``,
chosen per robot with **the classifier the bench plans with** on **held-out terrains of the
training family** (round 11, issue 28): ``derived_seed(TRAIN_SEED, "runs", i)`` for i =
``train_runs`` … (bench/path_models.py ``held_out_seeds``) — terrain of the training runs'
generator that no training run is on and that is never a test terrain (bench/paths.py checks).

On each held-out terrain at the bench's size, observed as the bench observes its terrains, the
planning classifier's P, the terrain's ``stuck_mask`` and the bench's pairs: bench/p_max_choice.py
counts per p_max the pairs failed (refused though a stuck-free path connects them, or the
constrained shortest path stuck) and bench/lambda_choice.py per λ factor the pairs stuck and the
median length regret; each rule's ``pick`` over the terrains' sums decides.

Why not cross-fitting (rounds 9–10): classifiers trained on parts of the training runs put P on
another level than the planning classifier (a median P on stuck cells of 0.49 against 0.071;
each training's Platt map is fitted on its own few validation terrains), so the p_max chosen
with them (0.7) walled off 2 % of the planning classifier's stuck entries. Scoring further
terrains with the planning classifier itself chooses for the P the bench plans with.

The choice is stored in the bench's cache under the classifier's key and the terrains' settings;
the terrains run in ``workers`` processes when more than one (each terrain is independent)."""

from __future__ import annotations

import hashlib
import json
from collections.abc import Callable
from concurrent.futures import ProcessPoolExecutor
from functools import partial
from multiprocessing import get_context
from pathlib import Path

from bench.lambda_choice import FACTOR_GRID, REGRET_BUDGET, outcomes_on, pooled, summarise
from bench.lambda_choice import pick as pick_factor
from bench.p_max_choice import cached_choice, counts_on, summed, training_terrain
from bench.p_max_choice import pick as pick_p_max
from bench.stuck_paths import P_MAX_GRID, classifier_key


def terrain_lines(seed: int, classifier, robot: str, settings, observe: Callable) -> dict:
    """Both rules' counts on the held-out terrain of ``seed`` (one P layer, one stuck mask)."""
    terrain = training_terrain(classifier, robot, seed, settings, observe)
    return {"seed": seed, "p_max_counts": counts_on(terrain), "lambda_outcomes": outcomes_on(terrain)}


def decide(lines: list[dict], settings) -> dict:
    """Each rule's pick from the held-out terrains' lines (:func:`terrain_lines`), with the counts."""
    counts = summed([line["p_max_counts"] for line in lines])
    factors = summarise(pooled([line["lambda_outcomes"] for line in lines]))
    where = (f"on {len(lines)} held-out terrains of the training family (i = {settings.train_runs} … "
             f"{settings.train_runs + len(lines) - 1}), P from the planning classifier (all the training runs)")
    return {"p_max": {"p_max": pick_p_max(counts), "counts": {str(p): counts[p] for p in P_MAX_GRID},
                      "rule": "p_max of the grid with the fewest pairs failed (refused though a stuck-free path "
                              "connects them, or the constrained shortest path stuck; ties: the largest), " + where},
            "lambda": {"factor": pick_factor(factors), "counts": {str(f): factors[f] for f in FACTOR_GRID},
                       "rule": f"λ = factor × the planned costmap's median; the factor with the fewest stuck pairs "
                               f"among those whose median regret is within {REGRET_BUDGET} (unit costs: in length; "
                               f"ties: the smallest), " + where},
            "terrains": [line["seed"] for line in lines]}


def choose_settings(settings, robot: str, classifier, seeds: list[int], cache: Path | None, observe: Callable,
                    log: Callable[[str], None], workers: int = 1) -> dict:
    """``{"p_max": …, "lambda": …, "terrains", "seconds"}``: ``robot``'s p_max and λ factor
    (module docstring) with the counts that decided them, ``classifier`` scoring the held-out
    terrains ``seeds`` (``observe(terrain, robot, seed)``: the bench's observed map); stored in
    ``cache`` (None: not stored)."""
    def choose() -> dict:
        one = partial(terrain_lines, classifier=classifier, robot=robot, settings=settings, observe=observe)
        if workers > 1:
            with ProcessPoolExecutor(min(workers, len(seeds)), mp_context=get_context("spawn")) as pool:
                lines = list(pool.map(one, seeds))
        else:
            lines = [one(seed) for seed in seeds]
        return decide(lines, settings)

    file = None if cache is None else cache / f"{robot}-choice-{classifier_key(settings, robot)}-{terrains_key(settings, seeds)}.json"
    return cached_choice(file, choose, lambda chosen: f"{robot}: p_max {chosen['p_max']['p_max']}, λ factor "
                                                      f"{chosen['lambda']['factor']} chosen on {len(seeds)} held-out "
                                                      f"terrains ({chosen['seconds']:.0f} s)", log)


def terrains_key(settings, seeds: list[int]) -> str:
    """12 hex digits naming the held-out terrains and what the choices read of the settings."""
    fields = [seeds, settings.size_m, settings.pairs, settings.min_pair_m, settings.edge_m, settings.truth_headings]
    return hashlib.sha256(json.dumps(fields).encode()).hexdigest()[:12]
