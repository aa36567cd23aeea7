"""Where a model's gap to the floor comes from, on bench/floor_curve.py's validation fold: per
validation terrain and per band of the truth, the model's excess squared error over the truth's.

    python bench/floor_diagnose.py --case scarab2:velocity --runs 64 --val-start 4 [--seed 1]
                                   [--options JSON] [--epochs 100] --cache DIR --model DIR

The fold, the training set, the training (``costmodel.train``, the default recipe with
``--options`` on top) and the scored poses are bench/floor_curve.py's; the model is saved to
``--model`` and read from there when it exists (so the analysis can be repeated without
training again). With ``m`` the model's prediction, ``t`` the truth at the pose's yaw and ``y``
the measured cost, ``(m − y)² = (m − t)² + 2 (m − t)(t − y) + (t − y)²`` and the middle term
averages out (``t`` is ``y``'s expectation), so the model's excess MSE over the floor's is the
mean of ``(m − t)²``: ``excess``. Each band reports its share of the fold's excess, its mean
``m`` and ``t`` (a level error: the bias term ``(mean m − mean t)²``) and the rest (ranking
within the band). Prints one JSON line per terrain and per band, then the fold's.
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from bench.floor import gap_to_floor  # noqa: E402 - after the sys.path line above
from bench.floor_curve import SCORED_WINDOW, cached_run  # noqa: E402 - after the sys.path line above

# bands of the truth at the pose's yaw, in cost units (scarab2 velocity: 1 is free running, a
# stall is about 10)
TRUTH_BANDS = ((0.0, 2.0), (2.0, 5.0), (5.0, np.inf))


def trained_model(robot: str, cost: str, train_runs: list, *, epochs: int, seed: int, options: dict,
                  directory: Path):
    """The training of bench/floor_curve.py's :func:`measure`, saved to ``directory`` (read from
    there when it holds a model)."""
    import costmodel
    from costmodel.model.loading import load_model

    if directory.exists():
        return load_model(directory)
    model = costmodel.train(train_runs, robot=robot, cost=cost, epochs=epochs, seed=seed, **options)
    model.save(directory)
    return model


def pose_parts(model, validation: list, cost: str, constant: float) -> list[dict]:
    """Per validation terrain, the scored poses' prediction ``m``, truth ``t``, measured ``y``
    and the constant."""
    from costmodel.sim.truth import scored_poses

    parts = []
    for run, truth in validation:
        keep = scored_poses(run, cost, max(model.window, SCORED_WINDOW))
        rows, cols = run.pose_cells()
        parts.append({"m": model.score_cells(run.map, rows[keep], cols[keep], yaw=run.trajectory.yaw[keep]),
                      "t": truth[cost][keep], "y": run.cost(cost)[keep], "c": constant})
    return parts


def summary(m: np.ndarray, t: np.ndarray, y: np.ndarray, constant: float, total_excess: float) -> dict:
    """RMSEs, the gap and the excess decomposition of one set of poses (module docstring)."""
    rmse = {"model": float(np.sqrt(np.mean((m - y) ** 2))), "floor": float(np.sqrt(np.mean((t - y) ** 2))),
            "constant": float(np.sqrt(np.mean((constant - y) ** 2)))}
    excess = float(np.sum((m - t) ** 2))
    level = float(m.size * (m.mean() - t.mean()) ** 2)
    return {"n": int(m.size), "rmse": rmse,
            "floor_gap": gap_to_floor(rmse["model"], rmse["floor"], rmse["constant"]) if m.size > 1 else None,
            "excess_share": excess / total_excess, "level_share": level / total_excess,
            "mean_model": float(m.mean()), "mean_truth": float(t.mean()), "mean_measured": float(y.mean()),
            "corr_model_truth": float(np.corrcoef(m, t)[0, 1]) if m.size > 2 and m.std() > 0 else None}


def diagnose(parts: list[dict], val_start: int):
    """Yield the per-terrain, per-band and fold records of :func:`pose_parts`' poses."""
    m, t, y = (np.concatenate([part[key] for part in parts]) for key in ("m", "t", "y"))
    constant = parts[0]["c"]
    total = float(np.sum((m - t) ** 2))
    for index, part in enumerate(parts):
        yield {"scope": "terrain", "terrain": val_start + index,
               **summary(part["m"], part["t"], part["y"], constant, total)}
    for low, high in TRUTH_BANDS:
        inside = (t >= low) & (t < high)
        if inside.any():
            yield {"scope": "truth_band", "band": [low, None if high == np.inf else high],
                   **summary(m[inside], t[inside], y[inside], constant, total)}
    yield {"scope": "fold", **summary(m, t, y, constant, total)}


def main() -> None:
    from costmodel.core.robots import get_robot
    from costmodel.model.samples import extract_samples

    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--case", default="scarab2:velocity", help="robot:cost")
    parser.add_argument("--runs", type=int, default=64, help="training runs")
    parser.add_argument("--val", type=int, default=4, help="validation terrains")
    parser.add_argument("--val-start", type=int, default=0, help="the validation fold's first run")
    parser.add_argument("--seed", type=int, default=0, help="training seed")
    parser.add_argument("--epochs", type=int, default=100, help="most epochs (early stopping as the recipe)")
    parser.add_argument("--options", default="{}", help="costmodel.train options as JSON")
    parser.add_argument("--cache", type=Path, help="bench/floor_curve.py's cache of runs and truth")
    parser.add_argument("--model", type=Path, required=True, help="the trained model's directory")
    args = parser.parse_args()
    robot, cost = args.case.split(":", 1)
    validation = [cached_run(robot, args.val_start + i, args.cache, truth_of=cost) for i in range(args.val)]
    train_runs = [cached_run(robot, args.val_start + args.val + i, args.cache)[0] for i in range(args.runs)]
    profile = get_robot(robot)
    constant = float(extract_samples(train_runs, channels=profile.channels, window=profile.window,
                                     cost=cost).costs.mean())
    model = trained_model(robot, cost, train_runs, epochs=args.epochs, seed=args.seed,
                          options=json.loads(args.options), directory=args.model)
    base = {"robot": robot, "cost": cost, "runs": args.runs, "val_start": args.val_start, "seed": args.seed,
            "options": json.loads(args.options), "best_epoch": model.card["training"].get("best_epoch")}
    for record in diagnose(pose_parts(model, validation, cost, constant), args.val_start):
        print(json.dumps({**base, **record}), flush=True)


if __name__ == "__main__":
    main()
