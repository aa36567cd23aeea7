"""Paths that pay: the regret of planning on learned, geometric and constant costmaps, measured on
the simulator's truth, side by side in one run; prints one JSON line.

    python bench/paths.py --json [--seeds S1,S2,...] [--pairs N] [--members M] [--train-runs N] [--figures DIR]
                                 [--cache DIR] [--workers N] [--held-out-terrains N]

On simulated terrains no model trained on (terrain seeds ``--seeds``, default
:data:`DEFAULT_SEEDS`, 12 m squares of every area), for scarab2 (velocity, slope, difference)
and spot (angle), ``--pairs`` start/goal pairs per terrain at least 5 m apart, each planned
five ways with A* and the ``cost_distance`` objective (8-connected, corner cutting allowed):

* ``oracle``: on the truth (``costmodel.sim.truth_fields``, 8 heading bins — the bins grid moves
  read — and 8 Monte-Carlo draws), oriented ``[8, H, W]``;
* ``learned``: on the mean costmap of an ensemble of ``--members`` models (default
  :data:`MEMBERS`; ``costmodel.model.ensemble.train_ensemble``, each ``costmodel.train`` with the
  default recipe, seeds 0..M-1) trained on :data:`TRAIN_RUNS` runs over other terrains
  (``simulate_runs(robot, 20, 1400)``: terrain seeds ``derived_seed(1400, "runs", i)``,
  disjoint from the test seeds); ``--members 1``: one model;
* ``learned_k1``: on the learned mean + 1·σ (risk κ = 1) — only when the model gives σ (an
  ensemble; ``costmodel.model.costmaps.planning_costmap`` picks it up); otherwise null and ``sigma``
  says so;
* ``geometric``: on ``builtin:geometric`` (heading-aware for spot);
* ``shortest``: on a constant costmap (the shortest path).

Models score the map the robot's sensors give of the whole terrain (``observe_map`` from a grid
of poses 1 m apart, so that every cell is observed at short range, as along the training runs'
paths). Every path is evaluated on the truth with the same objective; regret = its truth cost /
the oracle's − 1 (≥ 0). A path is *stuck* when one of its steps crosses a cell where the
simulator's robot, heading the step's way, makes no headway (``stuck_mask``; both halves of a
step count). Start and goal cells are at least 1 m from the edge, scored by every costmap, and
not stuck in any heading.

Keys: ``regret_median``, ``regret_p90``, ``stuck_fraction`` (dicts over ``learned, learned_k1,
geometric, shortest``), aggregated over all robots, methods, terrains and pairs;
``oracle_stuck_fraction``; ``learned_pmax`` in ``stuck_fraction`` and the regrets, with
``refused_fraction`` and the whole of its figures under ``learned_pmax`` (the learned plan under
a chance constraint on a traversability classifier's P: bench/stuck_paths.py; ``p_max_choice``: per
robot the p_max it used, chosen with the planning classifier on held-out terrains of the training family,
bench/held_out_choice.py, bench/p_max_choice.py); ``learned_lambda`` the same way (the learned plan priced by
``λ·P/(1 − P)`` on that P, no constraint; ``lambda_choice``: per robot λ's factor of the costmap's median, chosen
on the same terrains, bench/lambda_choice.py); ``held_out_terrains``: their seeds; ``pairs`` (per terrain), ``terrains`` (seeds), ``paths`` (per
planner), ``seconds``; ``sigma`` (whether σ was available); ``cases``: per robot × method the
same figures plus ``train_seconds`` (null when loaded from the cache) and ``rmse`` on the test
runs (one 90 s run per terrain, on the poses a model scores: ``costmodel.sim.truth.
scored_poses``) of the learned model (on the mapped terrain, each pose's window alone at the
pose's yaw: ``score_cells``), the constant (the training mean), the truth binned as the
oracle plans on it (``floor``, as ``costmodel.sim.floor_rmse``: the pose's cell and the
nearest of the 8 bins) and the truth at the pose's own yaw (``floor_pose``,
``costmodel.sim.truth.pose_truth``, 16 draws: the floor of a model of cell and continuous
heading); ``floor_gap`` = (learned − floor) / (constant − floor), 0 as good as the truth, 1
no better than the constant, and ``floor_gap_pose`` the same on ``floor_pose``;
``geometric_seconds_1024``: one ``builtin:geometric`` costmap of a 1024² map per robot.

``--floor-only`` prints just the per-case RMSE figures (``cases``: robot, cost, ``rmse``,
``floor_gap``, ``floor_gap_pose``), without planning; :func:`floor_figures` computes them
for any models (e.g. heading-aware ones, ``costmodel.model.heading_model``).

The models and their settings are bench/path_models.py's, the figures from the records
bench/path_stats.py's. Trained models are cached in ``--cache`` (default ~/.cache/terrex/bench-paths) under a digest of
the training code, its defaults and the training runs' seeds: a changed recipe retrains.
``--workers N`` plans the test terrains in N processes (bench/path_terrains.py; the same figures).
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import time
from concurrent.futures import ProcessPoolExecutor
from functools import partial
from multiprocessing import get_context
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from costmodel.model.geometric import GeometricModel  # noqa: E402 - after the sys.path line above
from bench.floor import floor_entry, squared_errors  # noqa: E402 - after the sys.path line above
from bench.path_terrains import (POSE_TRUTH_DRAWS, TerrainRecords, log_to_stderr, mapped,  # noqa: E402 - after the sys.path line above
                                 terrain_records)
from bench.stuck_paths import train_classifiers  # noqa: E402 - after the sys.path line above
from bench.held_out_choice import choose_settings  # noqa: E402 - after the sys.path line above
from bench.timing import timed  # noqa: E402 - after the sys.path line above
from bench.path_models import (CASES, DEFAULT_SEEDS, HELD_OUT_TERRAINS, MEMBERS, TRAIN_RUNS, Settings,  # noqa: E402 - after the sys.path line above
                               held_out_seeds, train_models, train_terrain_seeds, training_runs)
from bench.path_stats import aggregate  # noqa: E402 - after the sys.path line above

DEFAULT_CACHE = Path(os.environ.get("XDG_CACHE_HOME", Path.home() / ".cache")) / "terrex" / "bench-paths"


def run_bench(settings: Settings, *, cache: Path | None = DEFAULT_CACHE, figures: Path | None = None,
              log=lambda text: None, workers: int = 1) -> dict:
    """Every figure of the module docstring, as a dict; the test terrains in ``workers``
    processes (bench/path_terrains.py)."""
    began = time.perf_counter()
    held_out = held_out_seeds(settings)
    overlap = set(train_terrain_seeds(settings) + held_out) & set(settings.seeds)
    if overlap:
        raise SystemExit(f"test terrain seeds {sorted(overlap)} are training or held-out training terrains")
    models = train_models(settings, cache, log)
    robots = sorted({robot for robot, _ in settings.cases})
    classifiers = train_classifiers(settings, robots, lambda robot: training_runs(robot, settings), cache, log)
    choices = {robot: choose_settings(settings, robot, classifiers[robot][0], held_out, cache, mapped, log, workers)
               for robot in robots}
    p_max = {robot: choice["p_max"]["p_max"] for robot, choice in choices.items()}
    factors = {robot: choice["lambda"]["factor"] for robot, choice in choices.items()}
    part = partial(terrain_records, settings=settings, models=models, classifiers=classifiers, p_max=p_max,
                   factors=factors, figures=figures)
    if workers > 1:
        with ProcessPoolExecutor(workers, mp_context=get_context("spawn")) as pool:
            parts = list(pool.map(partial(part, log=log_to_stderr), settings.seeds))
    else:
        parts = [part(seed, log=log) for seed in settings.seeds]
    kept = TerrainRecords.empty(settings, p_max, factors)
    for found in parts:
        kept.extend(found)
    records, constrained, priced = kept.records, kept.constrained, kept.priced
    rmse_parts, sigma_available, drawn = kept.rmse_parts, kept.sigma_available, kept.drawn
    result = aggregate(records, settings, sigma_available)
    constrained.merge_into(result)
    priced.merge_into(result)
    result["classifier_train_seconds"] = {robot: seconds for robot, (_, seconds) in classifiers.items()}
    result["p_max_choice"] = {robot: {**choice["p_max"], "seconds": choice["seconds"]} for robot, choice in choices.items()}
    result["lambda_choice"] = {robot: choice["lambda"] for robot, choice in choices.items()}
    result["held_out_terrains"] = held_out
    for entry in result["cases"]:
        case = (entry["robot"], entry["cost"])
        entry.update(floor_entry(rmse_parts[case]))
        entry["train_seconds"] = models[case][2]   # None: loaded from the cache
    result["geometric_seconds_1024"] = geometric_seconds(robots)
    result["seconds"] = time.perf_counter() - began
    if figures is not None:
        result["figures"] = [str(path) for path in drawn]
    return result


def floor_figures(models: dict, settings: Settings, log=lambda text: None) -> list[dict]:
    """Per case of ``models`` (``{(robot, cost): (model, constant)}``, any model with
    ``score_cells``, ``window`` and ``cost_method``) the RMSE figures of :func:`floor_entry`
    on the test terrains' runs, without planning."""
    from costmodel.sim import generate_terrain, simulate_run, truth_fields
    from costmodel.sim.truth import pose_truth

    parts: dict = {case: {} for case in models}
    for seed in settings.seeds:
        terrain = generate_terrain(seed, size_m=settings.size_m)
        for robot in sorted({robot for robot, _ in models}):
            methods = [cost for r, cost in models if r == robot]
            truths = truth_fields(terrain, robot, methods=methods, headings=settings.truth_headings,
                                  draws=settings.truth_draws)
            observed = mapped(terrain, robot, seed)
            run = simulate_run(terrain, robot, seed)
            pose_truths = pose_truth(terrain, run, methods=methods, draws=POSE_TRUTH_DRAWS)
            for cost in methods:
                model, constant = models[(robot, cost)]
                errors = squared_errors(model, constant, observed, run, truths[cost].mean, pose_truths)
                for key, values in errors.items():
                    parts[(robot, cost)].setdefault(key, []).append(values)
            log(f"terrain {seed} {robot}: floor figures")
    return [{"robot": robot, "cost": cost, **floor_entry(parts[(robot, cost)])} for robot, cost in models]


def geometric_seconds(robots: list[str]) -> dict:
    """Seconds of one builtin:geometric costmap of a 1024² map, per robot (best of 3)."""
    from scipy import ndimage

    from costmodel.core.terrain_map import TerrainMap

    rng = np.random.default_rng(0)
    terrain = TerrainMap({"elevation": (0.3 * ndimage.gaussian_filter(rng.normal(size=(1024, 1024)), 6)
                                        ).astype(np.float32)}, resolution=0.075)
    out = {}
    for robot in robots:
        model = GeometricModel(robot)
        out[robot] = min(timed(lambda: model.costmap(terrain))[0] for _ in range(3))  # noqa: B023 - called in this iteration
    return out


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--json", action="store_true", help="print one JSON line (the default)")
    parser.add_argument("--seeds", help=f"comma list of test terrain seeds (default {','.join(map(str, DEFAULT_SEEDS))})")
    parser.add_argument("--pairs", type=int, default=10, help="start/goal pairs per terrain (default 10)")
    parser.add_argument("--members", type=int, default=MEMBERS,
                        help=f"ensemble size of the learned model (default {MEMBERS}; 1: one model, no σ)")
    parser.add_argument("--figures", type=Path, metavar="DIR", help="draw paths_<robot>_<cost>.png into DIR")
    parser.add_argument("--cache", type=Path, default=DEFAULT_CACHE, help=f"trained models (default {DEFAULT_CACHE})")
    parser.add_argument("--no-cache", action="store_true", help="train every model afresh")
    parser.add_argument("--floor-only", action="store_true",
                        help="print only the per-case RMSE figures and floor gaps (no planning)")
    parser.add_argument("--cases", help="comma list of robot:cost cases (default every one of CASES)")
    parser.add_argument("--architecture", help="the learned model's architecture_id (default the robot's for "
                                               "the cost: costmodel.learn.recipe.DEFAULT_ARCHITECTURES)")
    parser.add_argument("--workers", type=int, default=1,
                        help="processes for the test terrains (default 1; bench/path_terrains.py)")
    parser.add_argument("--train-runs", type=int, default=TRAIN_RUNS,
                        help=f"simulated training runs per robot (default {TRAIN_RUNS}; fewer: a reduced bench)")
    parser.add_argument("--held-out-terrains", type=int, default=HELD_OUT_TERRAINS,
                        help=f"training-family terrains the p_max and λ choices score (default {HELD_OUT_TERRAINS})")
    args = parser.parse_args()
    seeds = tuple(int(s) for s in args.seeds.split(",")) if args.seeds else DEFAULT_SEEDS
    cases = tuple(tuple(case.split(":", 1)) for case in args.cases.split(",")) if args.cases else CASES
    settings = Settings(seeds=seeds, pairs=args.pairs, members=args.members, cases=cases, train_runs=args.train_runs,
                        held_out_terrains=args.held_out_terrains,
                        train_options={"architecture_id": args.architecture} if args.architecture else {})
    def log(text: str) -> None:
        print(text, file=sys.stderr, flush=True)

    cache = None if args.no_cache else args.cache
    if args.floor_only:
        began = time.perf_counter()
        models = {case: (model, constant) for case, (model, constant, _) in train_models(settings, cache, log).items()}
        result = {"cases": floor_figures(models, settings, log), "terrains": list(seeds),
                  "seconds": time.perf_counter() - began}
    else:
        result = run_bench(settings, cache=cache, figures=args.figures, log=log, workers=args.workers)
    print(json.dumps(result, separators=(",", ":")))


if __name__ == "__main__":
    main()
