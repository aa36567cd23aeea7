"""The gap to the floor by inner cross-validation on bench/paths.py's *training* terrain only:
a learning curve (training-set sizes) and a comparison of recipes, with the fitted linear
geometric baseline on the same poses; prints one JSON line per (case, size, label).

    python bench/floor_curve.py --cases scarab2:velocity,spot:angle [--sizes 8,16,32] [--val 4]
                                [--val-start 0] [--epochs 100] [--options JSON] [--label NAME]
                                [--cache DIR] [--seeds 0,1,2]
    python bench/floor_curve.py --plot RESULTS.jsonl --out FIGURE.png

The terrains are bench/paths.py's training family (``derived_seed(1400, "runs", i)``, 20 m, one
90 s run each; never its test seeds 1401-1406): runs ``s .. s+val-1`` are the validation fold
(``s`` = ``--val-start``, default 0), runs ``s+val .. s+val+n-1`` the training set of size ``n``
(so a smaller set is part of a larger one). ``--cache DIR`` keeps the simulated runs and the
validation poses' truth (deterministic for their seeds) so that later invocations skip them. Each case trains ``costmodel.train`` (the default recipe and the robot's default
architecture, with ``--epochs`` at most and ``--options`` on top) and is scored on the
validation runs' poses (``costmodel.sim.truth.scored_poses`` of :data:`SCORED_WINDOW` cells,
the same for every model), each window alone at the pose's yaw (``score_cells``). The
floor is the truth at each pose's own yaw (``costmodel.sim.truth.pose_truth``, 16 draws; the
binned ``truth_fields`` of a 20 m scarab2 terrain costs minutes) and the constant is the
training samples' mean cost, so ``floor_gap = (model − floor) / (constant − floor)`` is
bench/paths.py's ``floor_gap_pose``. ``linear_gap`` is the same for the fitted linear
geometric baseline (``costmodel.experiments.geometric``, least squares on the training poses).
``--seeds`` trains one model per training seed (its own initialisation, batch order and
validation terrains) and, with more than one, adds a record of their mean (``"seed": "mean"``):
what an ensemble of those members (``costmodel.learn.ensembles``, member ``k`` seed ``seed + k``)
predicts. Each record also scores the same training's network before its shrink fall-back
(``no_fallback``: the recipe's ``fallback`` None, :func:`without_fallback`), so one training
compares the two rules on the fold.
"""

from __future__ import annotations

import argparse
import copy
import json
import sys
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from bench.floor import gap_to_floor  # noqa: E402 - after the sys.path line above
from bench.path_models import TRAIN_SEED  # noqa: E402 - after the sys.path line above

POSE_TRUTH_DRAWS = 16
# every model is scored on the poses whose window of this many cells lies on the map: the widest
# design (spot's heading-aware 16 + 2 × 3), so that records of any architecture share their poses
SCORED_WINDOW = 22
RUN_SECONDS = 90.0


def training_terrain(index: int):
    """Training terrain ``index`` of bench/paths.py's family (the same for every robot)."""
    from costmodel.sim import generate_terrain
    from costmodel.sim.seeds import derived_seed

    return generate_terrain(derived_seed(TRAIN_SEED, "runs", index), size_m=20.0)


def terrain_run(robot: str, index: int):
    """``(terrain, run)`` of training terrain ``index`` of bench/paths.py's family."""
    from costmodel.sim import simulate_run
    from costmodel.sim.seeds import derived_seed

    terrain = training_terrain(index)
    return terrain, simulate_run(terrain, robot, derived_seed(TRAIN_SEED, "runs", index), duration_s=RUN_SECONDS)


def cached_run(robot: str, index: int, cache: Path | None, truth_of: str | None = None):
    """``(run, truth)``: training terrain ``index``'s run and, with ``truth_of`` a cost method,
    its poses' truth (``pose_truth``; else None), read from ``cache`` when there and written to it
    when not."""
    from costmodel import read_run, write_run
    from costmodel.io.npyfile import read_stored_npy
    from costmodel.sim.truth import pose_truth

    run_file = None if cache is None else cache / f"{robot}-{index}.h5"
    truth_file = None if cache is None or truth_of is None else cache / f"{robot}-{index}-{truth_of}.npy"
    if run_file is not None and run_file.exists() and (truth_file is None or truth_file.exists()):
        if truth_of is None or truth_file is None:
            return read_run(run_file), None
        run = read_run(run_file)
        # checked as any .npy from disk is: exactly one value per pose of the run, before the data
        return run, {truth_of: read_stored_npy(truth_file, (len(run.trajectory),))}
    terrain, run = terrain_run(robot, index)
    truth = None if truth_of is None else pose_truth(terrain, run, methods=[truth_of], draws=POSE_TRUTH_DRAWS)
    if run_file is not None:
        run_file.parent.mkdir(parents=True, exist_ok=True)
        write_run(run_file, run)
        if truth_file is not None and truth is not None and truth_of is not None:
            np.save(truth_file, truth[truth_of])
    return run, truth


def linear_baseline(train_runs: list, cost: str):
    """The fitted linear geometric baseline of ``cost`` on the training runs' poses."""
    from costmodel.experiments.geometric import LinearGeometric, pose_features

    features = np.concatenate([pose_features(run) for run in train_runs])
    costs = np.concatenate([run.cost(cost) for run in train_runs])
    keep = np.isfinite(costs) & (costs > 0) & np.isfinite(features).all(axis=1)
    return LinearGeometric(features[keep], costs[keep])


def gaps(model, baseline, constant: float, validation: list, cost: str) -> dict:
    """RMSE of the model, the baseline, the constant and the floor on the validation poses, and
    the gaps to the floor (module docstring)."""
    from costmodel.experiments.geometric import pose_features
    from costmodel.sim.truth import scored_poses

    errors: dict[str, list[np.ndarray]] = {"model": [], "linear": [], "constant": [], "floor": []}
    for run, truth in validation:
        keep = scored_poses(run, cost, max(model.window, SCORED_WINDOW))
        measured = run.cost(cost)[keep]
        rows, cols = run.pose_cells()
        predicted = model.score_cells(run.map, rows[keep], cols[keep], yaw=run.trajectory.yaw[keep])
        errors["model"].append(predicted - measured)
        errors["linear"].append(baseline.predict(pose_features(run)[keep]) - measured)
        errors["constant"].append(constant - measured)
        errors["floor"].append(truth[cost][keep] - measured)
    rmse = {key: float(np.sqrt(np.mean(np.concatenate(values) ** 2))) for key, values in errors.items()}
    return {"rmse": rmse, "n": int(sum(part.size for part in errors["model"])),
            "floor_gap": gap_to_floor(rmse["model"], rmse["floor"], rmse["constant"]),
            "linear_gap": gap_to_floor(rmse["linear"], rmse["floor"], rmse["constant"])}


class MeanOf:
    """The mean prediction of several models (an ensemble of separately trained members)."""

    def __init__(self, models: list) -> None:
        self.models = models
        self.window = max(model.window for model in models)

    def score_cells(self, terrain, rows, cols, yaw) -> np.ndarray:
        return np.mean([model.score_cells(terrain, rows, cols, yaw=yaw) for model in self.models], axis=0)


def without_fallback(model):
    """The trained ``model`` as it was before its shrink fall-back (its network un-shrunk by the
    card's α, ``costmodel.learn.fallback.unshrink_network``; a residual model keeps its linear
    part), or None where the fall-back made it the constant (α = 0)."""
    from costmodel.learn.fallback import unshrink_network

    record = model.card["training"]["fallback"]
    if record["alpha"] == 0:
        return None
    network = copy.deepcopy(model.network)
    if record["alpha"] < 1:
        unshrink_network(network, record["level"], record["alpha"])
    return type(model)(network, model.card)


def network_beats_constant(training: dict) -> bool | None:
    """Whether the training's network had a lower RMSE than the constant on its own validation
    terrains (None without the record)."""
    record = training.get("fallback", {})
    if "val_rmse_network" not in record:
        return None
    return bool(record["val_rmse_network"] < record["val_rmse_constant"])


def no_fallback_gaps(models: list, baseline, constant: float, validation: list, cost: str) -> dict | None:
    """:func:`gaps`' RMSEs and ``floor_gap`` of the models' mean before their fall-backs (None
    where one of them is the constant)."""
    raw = [without_fallback(model) for model in models]
    if any(model is None for model in raw):
        return None
    scored = gaps(raw[0] if len(raw) == 1 else MeanOf(raw), baseline, constant, validation, cost)
    return {"rmse": scored["rmse"]["model"], "floor_gap": scored["floor_gap"]}


def measure(robot: str, cost: str, sizes: list[int], val: int, epochs: int, options: dict, label: str,
            log=lambda text: None, *, val_start: int = 0, cache: Path | None = None, seeds: tuple[int, ...] = (0,)):
    """Yield one record per training-set size and seed, and with several seeds one of their
    mean (module docstring)."""
    import costmodel
    from costmodel.core.robots import get_robot
    from costmodel.model.samples import extract_samples

    validation = [cached_run(robot, val_start + i, cache, truth_of=cost) for i in range(val)]
    profile = get_robot(robot)
    pool = [cached_run(robot, val_start + val + i, cache)[0] for i in range(max(sizes))]
    for size in sizes:
        train_runs = pool[:size]
        constant = float(extract_samples(train_runs, channels=profile.channels, window=profile.window,
                                         cost=cost).costs.mean())
        baseline = linear_baseline(train_runs, cost)
        base = {"robot": robot, "cost": cost, "label": label, "runs": size, "val_runs": val, "val_start": val_start,
                "options": options, "epochs": epochs}
        models, seconds_all = [], []
        for seed in seeds:
            began, cpu_began = time.perf_counter(), time.process_time()
            model = costmodel.train(train_runs, robot=robot, cost=cost, epochs=epochs, seed=seed, **options)
            seconds, cpu_seconds = time.perf_counter() - began, time.process_time() - cpu_began
            models.append(model)
            seconds_all.append(seconds)
            training = model.card["training"]
            record = {**base, "seed": seed, "architecture": model.card["architecture"]["id"],
                      "epochs_run": training.get("epochs_run"), "best_epoch": training.get("best_epoch"),
                      "alpha": training.get("fallback", {}).get("alpha"), "train_seconds": round(seconds, 1),
                      # CPU seconds of this process: on a shared machine less inflated than the wall's
                      "train_cpu_seconds": round(cpu_seconds, 1), "fallback_rule": training.get("fallback", {}).get("rule"),
                      # the "constant" rule keeps the network where it beats the constant here
                      "network_beats_constant_on_validation": network_beats_constant(training),
                      **gaps(model, baseline, constant, validation, cost),
                      "no_fallback": no_fallback_gaps([model], baseline, constant, validation, cost)}
            unshrunk = record["no_fallback"]["floor_gap"] if record["no_fallback"] else None
            log(f"{robot} {cost} {label} {size} runs seed {seed}: gap {record['floor_gap']:.3f}, "
                f"no fall-back {unshrunk} ({seconds:.0f} s)")
            yield record
        if len(models) > 1:
            record = {**base, "seed": "mean", "seeds": list(seeds), "architecture": models[0].card["architecture"]["id"],
                      "train_seconds": round(sum(seconds_all), 1),
                      **gaps(MeanOf(models), baseline, constant, validation, cost),
                      "no_fallback": no_fallback_gaps(models, baseline, constant, validation, cost)}
            log(f"{robot} {cost} {label} {size} runs, mean of {len(models)}: gap {record['floor_gap']:.3f}")
            yield record

def plot(results: Path, out: Path) -> None:
    """floor_gap against the training-set size, one line per case and label, with the linear
    baseline dashed (records of several seeds' mean left out)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    # one model's records (an ensemble's mean, seed "mean", is not a point of the curve)
    records = [record for record in (json.loads(line) for line in results.read_text().splitlines() if line.strip())
               if record.get("seed") != "mean"]
    figure, axis = plt.subplots(figsize=(6.4, 4.2))
    series: dict[tuple[str, str, str], list[dict]] = {}
    for record in records:
        series.setdefault((record["robot"], record["cost"], record["label"]), []).append(record)
    for (robot, cost, label), points in sorted(series.items()):
        points.sort(key=lambda r: r["runs"])
        runs = [r["runs"] for r in points]
        line, = axis.plot(runs, [r["floor_gap"] for r in points], "o-",
                          label=f"{robot} {cost} ({points[0]['architecture'].removeprefix('terrex-')}, {label})")
        axis.plot(runs, [r["linear_gap"] for r in points], "--", color=line.get_color(), alpha=0.6)
    axis.axhline(0.25, color="grey", linewidth=0.8, label="target 0.25")
    axis.set_ylim(0.0, 1.0)
    axis.set_xscale("log", base=2)
    axis.set_xlabel("training runs (90 s, one 20 m terrain each)")
    axis.set_ylabel("floor_gap, validation terrains (dashed: linear fit)")
    axis.legend(fontsize=7)
    figure.tight_layout()
    figure.savefig(out, dpi=120)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--cases", default="scarab2:velocity,scarab2:slope,spot:angle", help="robot:cost list")
    parser.add_argument("--sizes", default="8,16,32", help="training-set sizes (runs)")
    parser.add_argument("--val", type=int, default=4, help="validation terrains (runs 0 .. val-1)")
    parser.add_argument("--val-start", type=int, default=0, help="the validation fold's first run")
    parser.add_argument("--cache", type=Path, help="keep the simulated runs and the validation truth here")
    parser.add_argument("--epochs", type=int, default=100, help="most epochs (early stopping as the recipe)")
    parser.add_argument("--options", default="{}", help="costmodel.train options as JSON")
    parser.add_argument("--label", default="default", help="the records' label")
    parser.add_argument("--seeds", default="0", help="training seeds (several: also their mean's record)")
    parser.add_argument("--plot", type=Path, metavar="RESULTS", help="draw RESULTS (JSON lines) to --out")
    parser.add_argument("--out", type=Path, help="the figure (with --plot)")
    args = parser.parse_args()
    if args.plot:
        plot(args.plot, args.out)
        return
    sizes = [int(size) for size in args.sizes.split(",")]
    for case in args.cases.split(","):
        robot, cost = case.split(":", 1)
        for record in measure(robot, cost, sizes, args.val, args.epochs, json.loads(args.options), args.label,
                              log=lambda text: print(text, file=sys.stderr, flush=True),
                              val_start=args.val_start, cache=args.cache,
                              seeds=tuple(int(seed) for seed in args.seeds.split(","))):
            print(json.dumps(record), flush=True)


if __name__ == "__main__":
    main()
