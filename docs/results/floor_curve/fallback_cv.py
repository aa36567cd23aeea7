"""Issue 23 round 9: the recipe's fall-back rules compared on the same trainings, by
bench/floor_curve.py's inner cross-validation (its training terrain family only).

    python docs/results/floor_curve/fallback_cv.py ROBOT COST SIZE VAL_START CACHE SEEDS

Each training is bench/floor_curve.py's (``costmodel.train``, the default recipe, at most 100
epochs). The network as early stopping left it is copied just before the fall-back
(``costmodel.learn.training.fall_back``, watched here), so one training gives all three rules'
models: ``shrink`` (the recipe's: pulled toward the constant by the α its validation terrains
choose: the trained model itself) and none (the network); ``constant`` (the network, or the
constant where its validation RMSE is not below the constant's) is the latter where
``network_beats_constant_on_validation``, else the constant (gap 1). One JSON line per (seed,
rule) with bench/floor_curve.py's keys and ``label`` ``fallback-<rule>``. Not for
``terrex-residual-v1`` (its network is the residual's, inside the linear fit).
"""
import copy
import json
import sys
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[3]))   # the repository root
import costmodel
import costmodel.learn.training as training
from bench import floor_curve as fc
from costmodel.core.robots import get_robot
from costmodel.model.samples import extract_samples

robot, cost, size, val_start, cache = sys.argv[1], sys.argv[2], int(sys.argv[3]), int(sys.argv[4]), Path(sys.argv[5])
seeds = [int(s) for s in sys.argv[6].split(",")]
profile = get_robot(robot)
validation = [fc.cached_run(robot, val_start + i, cache, truth_of=cost) for i in range(4)]
pool = [fc.cached_run(robot, val_start + 4 + i, cache)[0] for i in range(size)]
constant = float(extract_samples(pool, channels=profile.channels, window=profile.window, cost=cost).costs.mean())
baseline = fc.linear_baseline(pool, cost)
original = training.fall_back
before: list = []


def watched(network, train_samples, val_samples, rule="constant"):
    before.append(copy.deepcopy(network))
    return original(network, train_samples, val_samples, rule)


training.fall_back = watched
for seed in seeds:
    before.clear()
    began = time.perf_counter()
    model = costmodel.train(pool, robot=robot, cost=cost, epochs=100, seed=seed)
    seconds = time.perf_counter() - began
    record = model.card["training"]["fallback"]
    if model.card["architecture"]["id"] == "terrex-residual-v1":
        raise SystemExit("a residual model's network is inside its linear fit: not handled here")
    raw = training.model_of(before[-1], model.card)
    beats = record["val_rmse_network"] < record["val_rmse_constant"]
    kept = {"shrink": model, "none": raw}
    for rule, chosen in kept.items():
        out = {"robot": robot, "cost": cost, "label": f"fallback-{rule}", "runs": size, "val_runs": 4,
               "val_start": val_start, "seed": seed, "architecture": model.card["architecture"]["id"],
               "epochs_run": model.card["training"]["epochs_run"], "best_epoch": model.card["training"]["best_epoch"],
               "alpha": record["alpha"] if rule == "shrink" else 1.0, "train_seconds": round(seconds, 1),
               "network_beats_constant_on_validation": beats,
               **fc.gaps(chosen, baseline, constant, validation, cost)}
        print(json.dumps(out), flush=True)
        print(f"{robot} {cost} fold {val_start} seed {seed} {rule}: gap {out['floor_gap']:.3f} (α {record['alpha']}, "
              f"network beats constant on validation: {beats})", file=sys.stderr, flush=True)
