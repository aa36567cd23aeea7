"""Paths that pay: the regret of planning on learned, geometric and constant costmaps, measured on
the simulator's truth, side by side in one run; prints one JSON line.

    python bench/paths.py --json [--seeds S1,S2,...] [--pairs N] [--members M] [--train-runs N] [--figures DIR]
                                 [--cache DIR]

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
robot the p_max it used, chosen on the training terrains, bench/p_max_choice.py); ``learned_lambda`` the
same way (the learned plan priced by ``λ·P/(1 − P)`` on that P, no constraint; ``lambda_choice``: per robot
λ's factor of the costmap's median, chosen on the training terrains, bench/lambda_choice.py); ``pairs`` (per terrain), ``terrains`` (seeds), ``paths`` (per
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
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import time
from functools import partial
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

import planner  # noqa: E402 - after the sys.path line above
from costmodel.model.costmaps import planning_costmap  # noqa: E402 - after the sys.path line above
from costmodel.model.geometric import GeometricModel  # noqa: E402 - after the sys.path line above
from bench.floor import floor_entry, squared_errors  # noqa: E402 - after the sys.path line above
from bench.pairs import bench_pairs, path_stuck  # noqa: E402 - after the sys.path line above
from bench.stuck_paths import (PRICED, ConstrainedRecords, failure_lambda, p_stuck_layer,  # noqa: E402 - after the sys.path line above
                               plan_constrained, train_classifiers)
from bench.lambda_choice import choose_lambda  # noqa: E402 - after the sys.path line above
from bench.p_max_choice import choose_p_max  # noqa: E402 - after the sys.path line above
from bench.path_figures import draw_pair  # noqa: E402 - after the sys.path line above
from bench.timing import timed  # noqa: E402 - after the sys.path line above
from bench.path_models import (CASES, DEFAULT_SEEDS, MEMBERS, TRAIN_RUNS, Settings,  # noqa: E402 - after the sys.path line above
                               train_models, train_terrain_seeds, training_runs)
from bench.path_stats import OBJECTIVE, PLANNERS, aggregate  # noqa: E402 - after the sys.path line above

POSE_TRUTH_DRAWS = 16
DEFAULT_CACHE = Path(os.environ.get("XDG_CACHE_HOME", Path.home() / ".cache")) / "terrex" / "bench-paths"


# --- paths on the truth -------------------------------------------------------------------------

def plan_pair(costs: dict, start, goal) -> dict:
    """Each planner's path (cells) between start and goal; None where it has no costmap."""
    out = {}
    for name, (mean, sigma, risk) in costs.items():
        if mean is None:
            out[name] = None
            continue
        path = planner.plan(mean, start, goal, objective=OBJECTIVE, sigma=sigma, risk=risk)
        out[name] = path.cells if path.found else None
    return out


# --- the terrains ---------------------------------------------------------------------------------

def mapped(terrain, robot: str, seed: int):
    """The robot's observed map of the whole terrain, sensed from poses 1 m apart."""
    from costmodel.sim.seeds import stream
    from costmodel.sim.sensors import observe_map

    size = terrain.map.size_m[0]
    grid = np.arange(0.5, size, 1.0)
    x, y = np.meshgrid(grid, grid)
    return observe_map(terrain, robot, x.ravel(), y.ravel(), stream(seed, "bench-paths", robot, "map"))


def run_bench(settings: Settings, *, cache: Path | None = DEFAULT_CACHE, figures: Path | None = None,
              log=lambda text: None) -> dict:
    """Every figure of the module docstring, as a dict."""
    from costmodel.sim import generate_terrain, simulate_run, stuck_mask, truth_fields
    from costmodel.sim.truth import pose_truth

    began = time.perf_counter()
    overlap = set(train_terrain_seeds(settings)) & set(settings.seeds)
    if overlap:
        raise SystemExit(f"test terrain seeds {sorted(overlap)} are training terrains")
    models = train_models(settings, cache, log)
    robots = sorted({robot for robot, _ in settings.cases})
    classifiers = train_classifiers(settings, robots, lambda robot: training_runs(robot, settings), cache, log)
    choices = {robot: choose_p_max(settings, robot, partial(training_runs, robot, settings),
                                   train_terrain_seeds(settings), cache, mapped, log) for robot in robots}
    constrained = ConstrainedRecords(setting={robot: choice["p_max"] for robot, choice in choices.items()})
    lambdas = {robot: choose_lambda(settings, robot, partial(training_runs, robot, settings),
                                    train_terrain_seeds(settings), cache, mapped, log) for robot in robots}
    priced = ConstrainedRecords(setting={robot: choice["factor"] for robot, choice in lambdas.items()}, name=PRICED,
                                option="failure_factor")
    records = {case: {name: {"regret": [], "stuck": []} for name in PLANNERS + ("oracle",)}
               for case in settings.cases}
    rmse_parts: dict = {case: {} for case in settings.cases}
    sigma_available = {case: False for case in settings.cases}
    drawn = []
    for seed in settings.seeds:
        terrain = generate_terrain(seed, size_m=settings.size_m)
        for robot in robots:
            cases = [case for case in settings.cases if case[0] == robot]
            truths = truth_fields(terrain, robot, methods=[cost for _, cost in cases],
                                  headings=settings.truth_headings, draws=settings.truth_draws)
            stuck = stuck_mask(terrain, robot, settings.truth_headings)
            observed = mapped(terrain, robot, seed)
            run = simulate_run(terrain, robot, seed)
            pose_truths = pose_truth(terrain, run, methods=[cost for _, cost in cases], draws=POSE_TRUTH_DRAWS)
            geometric = planning_costmap(GeometricModel(robot), observed).mean
            learned = {case: planning_costmap(models[case][0], observed) for case in cases}
            p_stuck = p_stuck_layer(classifiers[robot][0], observed)
            eligible = np.isfinite(geometric if geometric.ndim == 2 else geometric.min(axis=0))
            eligible &= ~stuck.any(axis=0)
            for costs in learned.values():
                eligible &= np.isfinite(costs.mean if costs.mean.ndim == 2 else costs.mean.min(axis=0))
            pairs = bench_pairs(eligible, terrain.map.resolution, settings, seed, robot)
            shortest = np.ones(terrain.map.shape)
            for case in cases:
                truth = truths[case[1]].mean
                model_costs = learned[case]
                sigma_available[case] |= model_costs.sigma is not None
                costs = {"oracle": (truth, None, 0.0), "learned": (model_costs.mean, None, 0.0),
                         "learned_k1": (model_costs.mean if model_costs.sigma is not None else None,
                                        model_costs.sigma, 1.0),
                         "geometric": (geometric, None, 0.0), "shortest": (shortest, None, 0.0)}
                for start, goal in pairs:
                    paths = plan_pair(costs, start, goal)
                    best = planner.path_cost(truth, paths["oracle"], OBJECTIVE)
                    for name, cells in paths.items():
                        if cells is None:
                            continue
                        value = planner.path_cost(truth, cells, OBJECTIVE)
                        records[case][name]["regret"].append(value / best - 1.0)
                        records[case][name]["stuck"].append(path_stuck(stuck, cells))
                    constrained.add(case, plan_constrained(model_costs.mean, p_stuck, start, goal, OBJECTIVE,
                                                           constrained.setting[robot]),
                                    truth, stuck, paths["oracle"], paths["learned"], OBJECTIVE)
                    lam = failure_lambda(model_costs.mean, priced.setting[robot])
                    priced.add(case, plan_constrained(model_costs.mean, p_stuck, start, goal, OBJECTIVE, None, lam),
                               truth, stuck, paths["oracle"], paths["learned"], OBJECTIVE)
                    if figures is not None and seed == settings.seeds[0] and (start, goal) == pairs[0]:
                        drawn.append(draw_pair(figures, case, seed, terrain, truth, paths, start, goal, OBJECTIVE))
                model, constant, _ = models[case]
                for key, errors in squared_errors(model, constant, observed, run, truth, pose_truths).items():
                    rmse_parts[case].setdefault(key, []).append(errors)
            log(f"terrain {seed} {robot}: {len(pairs)} pairs")
    result = aggregate(records, settings, sigma_available)
    constrained.merge_into(result)
    priced.merge_into(result)
    result["classifier_train_seconds"] = {robot: seconds for robot, (_, seconds) in classifiers.items()}
    result["p_max_choice"] = choices
    result["lambda_choice"] = lambdas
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
    parser.add_argument("--train-runs", type=int, default=TRAIN_RUNS,
                        help=f"simulated training runs per robot (default {TRAIN_RUNS}; fewer: a reduced bench)")
    args = parser.parse_args()
    seeds = tuple(int(s) for s in args.seeds.split(",")) if args.seeds else DEFAULT_SEEDS
    cases = tuple(tuple(case.split(":", 1)) for case in args.cases.split(",")) if args.cases else CASES
    settings = Settings(seeds=seeds, pairs=args.pairs, members=args.members, cases=cases, train_runs=args.train_runs,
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
        result = run_bench(settings, cache=cache, figures=args.figures, log=log)
    print(json.dumps(result, separators=(",", ":")))


if __name__ == "__main__":
    main()
