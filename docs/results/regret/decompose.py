"""Where does path regret come from? bench/paths.py's planning set-up taken apart on **training
terrain** (issue 23, round 10):

    PYTHONPATH=. python docs/results/regret/decompose.py [--cases scarab2:velocity,...] [--first I]
                                [--terrains N] [--pairs N] [--cache DIR] [--out FILE]
    PYTHONPATH=. python docs/results/regret/decompose.py --summarise FILE [FILE ...]

Terrains: the bench's training family (``derived_seed(1400, "runs", i)``) for i = I … I + N − 1 (I ≥ 20),
12 m squares as the bench's: terrain no model here trained on (bench/paths.py's models train on
i = 0 … 19) and never a test seed (1401–1406). Models: bench/paths.py's (its cache, one model,
20 training runs). Pairs: the bench's rule. Every plan is A* with ``cost_distance`` on one
costmap below and is judged on the truth ``T`` (8 heading bins, 8 draws, as the oracle's):
regret = its truth cost / the oracle's − 1.

* ``oracle``: ``T`` itself (regret 0: a check);
* ``truth_redrawn``: the truth of 8 other Monte-Carlo draws — what the truth's own noise costs
  (the yardstick's floor: no model can be closer to ``T`` than another estimate of it);
* ``truth_map_frame``: ``T̄``, the mean of ``T`` over its bins — planning without headings, with
  every cell's cost exact: the map-frame set-up's share;
* ``truth_plus_error``: ``T + (L̄ − T̄)``, the truth with the model's heading-free error added back
  per cell (``L̄``: the learned costmap's mean over its bins): the model's error alone, headings
  exact;
* ``learned_map_frame``: ``L̄`` (the model's error and no headings);
* ``learned``: ``L`` as bench/paths.py plans on it (an oriented model's own bins);
* ``learned_affine``: ``a·L + b`` fitted to ``T`` by least squares on the terrain (a diagnostic
  that looks at the truth): the regret left once the model's level and contrast are right — its
  ranking of cells alone;
* ``geometric``: ``builtin:geometric``, the issue's yardstick.

Per case the error figures too: RMSE of ``L`` (on 8 bins) and of ``L̄`` against ``T``/``T̄``,
the spread of ``L̄`` over ``T̄``'s (``contrast``: < 1 a model that shrinks towards its mean), the
Pearson correlation of ``L̄`` and ``T̄`` and the fit's ``a``, ``b``. Writes one JSON line per
terrain × case (``--out``, default stdout) as it goes, with every pair's regret and stuck flag
per plan (``pairs_regret``, ``pairs_stuck``); ``--summarise`` pools such lines (of several runs
over disjoint terrains) into one line per case and one for all cases (``"case": "all"``).
Nothing is chosen here."""
import argparse
import json
import sys
import time
from pathlib import Path

import numpy as np

import planner
from bench.pairs import bench_pairs, path_stuck
from bench.path_models import Settings, TRAIN_SEED, train_models
from bench.paths import mapped
from bench.stuck_paths import on_bins
from costmodel.model.costmaps import planning_costmap
from costmodel.model.geometric import GeometricModel
from costmodel.sim import generate_terrain, stuck_mask, truth_fields
from costmodel.sim.seeds import derived_seed

OBJECTIVE = "cost_distance"
FIRST_HELD_OUT = 20          # bench/paths.py's models train on the family's runs 0 … 19
PLANS = ("oracle", "truth_redrawn", "truth_map_frame", "truth_plus_error", "learned_map_frame", "learned",
         "learned_affine", "geometric")


def heading_free(costs: np.ndarray) -> np.ndarray:
    """``[H, W]``: the mean over the bins of ``costs`` (``[K, H, W]``, ``[1, H, W]`` or ``[H, W]``)."""
    return costs if costs.ndim == 2 else costs.mean(axis=0)


def on_truth_bins(costs: np.ndarray, bins: int) -> np.ndarray:
    """``costs`` on the truth's ``bins`` heading bins: an oriented costmap's bins centred on the
    truth's (``on_bins``), a map-frame one the same in every bin."""
    if costs.ndim == 3 and costs.shape[0] > 1:
        return on_bins(costs, bins)
    return np.broadcast_to(heading_free(costs), (bins, *costs.shape[-2:]))


def affine_fit(learned: np.ndarray, truth: np.ndarray) -> tuple[float, float]:
    """``(a, b)`` of the least-squares ``truth ≈ a·learned + b`` over the entries both know."""
    keep = np.isfinite(learned) & np.isfinite(truth)
    a, b = np.polyfit(learned[keep].astype(np.float64), truth[keep].astype(np.float64), 1)
    return float(a), float(b)


def error_figures(learned: np.ndarray, truth: np.ndarray) -> dict:
    """How the learned costmap (on the truth's bins) differs from the truth, per entry and per cell."""
    mean_l, mean_t = heading_free(learned), heading_free(truth)
    keep, keep_cell = np.isfinite(learned) & np.isfinite(truth), np.isfinite(mean_l) & np.isfinite(mean_t)
    a, b = affine_fit(learned, truth)
    return {"rmse_oriented": float(np.sqrt(np.mean((learned[keep] - truth[keep]) ** 2))),
            "rmse_map_frame": float(np.sqrt(np.mean((mean_l[keep_cell] - mean_t[keep_cell]) ** 2))),
            "truth_heading_spread": float(np.mean(np.std(truth, axis=0))),
            "contrast": float(np.std(mean_l[keep_cell]) / np.std(mean_t[keep_cell])),
            "pearson_map_frame": float(np.corrcoef(mean_l[keep_cell], mean_t[keep_cell])[0, 1]), "a": a, "b": b}


def costmaps(learned: np.ndarray, truth: np.ndarray, redrawn: np.ndarray, geometric: np.ndarray) -> dict:
    """The costmap of every plan of the module docstring (``learned`` as planned, ``truth`` [K, H, W])."""
    on_bins_l = on_truth_bins(learned, truth.shape[0])
    a, b = affine_fit(on_bins_l, truth)
    floor = float(np.nanmin(truth[truth > 0]))      # the planner needs costs > 0
    return {"oracle": truth, "truth_redrawn": redrawn, "truth_map_frame": heading_free(truth),
            "truth_plus_error": np.maximum(truth + (heading_free(on_bins_l) - heading_free(truth)), floor),
            "learned_map_frame": heading_free(on_bins_l), "learned": learned,
            "learned_affine": np.maximum(a * learned + b, floor), "geometric": geometric}


def summary(records: list[dict]) -> dict:
    """Per plan over ``records`` (one per pair): regret median, p90, mean and the stuck share."""
    out: dict = {"pairs": len(records)}
    for name in PLANS:
        regret = np.array([r["regret"][name] for r in records if r["regret"][name] is not None])
        stuck = [r["stuck"][name] for r in records if r["stuck"][name] is not None]
        out[name] = {"median": float(np.median(regret)), "p90": float(np.percentile(regret, 90)),
                     "mean": float(regret.mean()), "stuck": float(np.mean(stuck))} if regret.size else None
    return out


def terrain_pairs(settings: Settings, seed: int, robot: str, cases: list, models: dict, log) -> list[dict]:
    """One record per case × pair on the terrain of ``seed``: each plan's regret and stuck flag."""
    terrain = generate_terrain(seed, size_m=settings.size_m)
    methods = [cost for _, cost in cases]
    truths = truth_fields(terrain, robot, methods=methods, headings=settings.truth_headings, draws=settings.truth_draws)
    redrawn = truth_fields(terrain, robot, methods=methods, headings=settings.truth_headings,
                           draws=settings.truth_draws, seed=derived_seed(seed, "regret", "redraw"))
    stuck = stuck_mask(terrain, robot, settings.truth_headings)
    observed = mapped(terrain, robot, seed)
    geometric = planning_costmap(GeometricModel(robot), observed).mean
    learned = {case: planning_costmap(models[case][0], observed).mean for case in cases}
    eligible = np.isfinite(heading_free(geometric)) & ~stuck.any(axis=0)
    for costs in learned.values():
        eligible &= np.isfinite(heading_free(costs))
    pairs = bench_pairs(eligible, terrain.map.resolution, settings, seed, robot)
    records = []
    for case in cases:
        truth = truths[case[1]].mean
        plans = costmaps(learned[case], truth, redrawn[case[1]].mean, geometric)
        errors = error_figures(on_truth_bins(learned[case], truth.shape[0]), truth)
        for start, goal in pairs:
            cells = {}
            for name, costs in plans.items():
                path = planner.plan(costs, start, goal, objective=OBJECTIVE)
                cells[name] = path.cells if path.found else None
            best = planner.path_cost(truth, cells["oracle"], OBJECTIVE)
            records.append({"robot": robot, "cost": case[1], "seed": seed, "errors": errors,
                            "regret": {name: None if c is None else planner.path_cost(truth, c, OBJECTIVE) / best - 1.0
                                       for name, c in cells.items()},
                            "stuck": {name: None if c is None else path_stuck(stuck, c) for name, c in cells.items()}})
    log(f"terrain {seed} {robot}: {len(pairs)} pairs")
    return records


def pooled_lines(lines: list[dict]) -> list[dict]:
    """One line per case and one for all cases (``"case": "all"``) from per-terrain lines."""
    def records(part: list[dict]) -> list[dict]:
        return [{"regret": {name: line["pairs_regret"][name][i] for name in PLANS},
                 "stuck": {name: line["pairs_stuck"][name][i] for name in PLANS}}
                for line in part for i in range(len(line["pairs_regret"]["oracle"]))]

    out = []
    for robot, case in sorted({(line["robot"], line["case"]) for line in lines}):
        part = [line for line in lines if (line["robot"], line["case"]) == (robot, case)]
        errors = {key: float(np.mean([line["errors"][key] for line in part])) for key in part[0]["errors"]}
        out.append({"robot": robot, "case": case, "terrains": sorted(line["seed"] for line in part),
                    "errors_mean_over_terrains": errors, **summary(records(part))})
    out.append({"case": "all", "terrains": sorted({line["seed"] for line in lines}), **summary(records(lines))})
    return out


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--cases", default="scarab2:velocity,scarab2:slope,scarab2:difference")
    parser.add_argument("--first", type=int, default=FIRST_HELD_OUT, help="the first terrain's index i (≥ 20)")
    parser.add_argument("--terrains", type=int, default=6, help="held-out training-family terrains (default 6)")
    parser.add_argument("--pairs", type=int, default=10)
    parser.add_argument("--cache", type=Path, help="bench/paths.py's model cache")
    parser.add_argument("--out", type=Path, help="JSON lines file (default stdout)")
    parser.add_argument("--summarise", type=Path, nargs="+", metavar="FILE", help="pool the lines of FILEs")
    args = parser.parse_args()
    if args.summarise:
        lines = [json.loads(text) for file in args.summarise for text in file.read_text().splitlines() if text]
        for line in pooled_lines([line for line in lines if "pairs_regret" in line]):
            print(json.dumps(line))
        return
    if args.first < FIRST_HELD_OUT:
        raise SystemExit(f"terrains below i = {FIRST_HELD_OUT} are the models' training terrains")
    cases = tuple(tuple(case.split(":", 1)) for case in args.cases.split(","))
    settings = Settings(pairs=args.pairs, members=1, cases=cases)
    seeds = [derived_seed(TRAIN_SEED, "runs", i) for i in range(args.first, args.first + args.terrains)]
    if set(seeds) & set(settings.seeds):
        raise SystemExit("a held-out training terrain is a test seed")
    out = args.out.open("a") if args.out else sys.stdout

    def log(text: str) -> None:
        print(text, file=sys.stderr, flush=True)

    began = time.perf_counter()
    models = train_models(settings, args.cache, log)
    for seed in seeds:
        for robot in sorted({robot for robot, _ in cases}):
            found = terrain_pairs(settings, seed, robot, [c for c in cases if c[0] == robot], models, log)
            for case in sorted({(r["robot"], r["cost"]) for r in found}):
                part = [r for r in found if (r["robot"], r["cost"]) == case]
                print(json.dumps({"robot": case[0], "case": case[1], "seed": seed, "errors": part[0]["errors"],
                                  **summary(part),
                                  "pairs_regret": {name: [r["regret"][name] for r in part] for name in PLANS},
                                  "pairs_stuck": {name: [r["stuck"][name] for r in part] for name in PLANS},
                                  "seconds": round(time.perf_counter() - began, 1)}), file=out, flush=True)


if __name__ == "__main__":
    main()
