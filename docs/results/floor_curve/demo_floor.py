"""The floor figures of bench/paths.py (``floor_gap``, ``floor_gap_pose``; bench/floor.py) on its
*test* terrains (seeds 1401-1406, 12 m) for models trained as the product's demo models are
(app/seed.py ``SeedConfig``: ``simulate_runs(robot, RUNS, FAMILY, size_m=20)``, ``costmodel.train``
with the default recipe, the profile's window, ``EPOCHS`` epochs, seed 0, as
app/worker.run_train calls it). A measurement, not a choice: nothing is chosen on these terrains.
One JSON line per case.

    python docs/results/floor_curve/demo_floor.py CACHE [RUNS [EPOCHS [FAMILY [OPTIONS_JSON]]]]
    (defaults: 4 runs, 8 epochs, family 0 — the demo's; CASES below)

``CACHE`` keeps each test terrain's binned truth (8 heading bins, 8 draws, as the bench) and
pose truth (16 draws), which are deterministic for their seeds and cost minutes per terrain,
so that a second model set is scored without recomputing them.
"""
import json
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[3]))
from bench.floor import floor_entry, squared_errors  # after the sys.path line above
from bench.path_models import Settings
from bench.path_terrains import POSE_TRUTH_DRAWS, mapped

CASES = (("scarab2", "velocity"), ("scarab2", "slope"), ("spot", "angle"))


def truths(terrain, seed: int, robot: str, methods: list[str], settings: Settings, cache: Path) -> tuple[dict, dict]:
    """``(binned truth mean [K, H, W], truth at each pose's yaw [N])`` per method, from ``cache``
    when there."""
    from costmodel.sim import simulate_run, truth_fields
    from costmodel.sim.truth import pose_truth

    files = {(kind, method): cache / f"{seed}-{robot}-{method}-{kind}.npy"
             for kind in ("binned", "pose") for method in methods}
    if not all(path.exists() for path in files.values()):
        binned = truth_fields(terrain, robot, methods=methods, headings=settings.truth_headings,
                              draws=settings.truth_draws)
        posed = pose_truth(terrain, simulate_run(terrain, robot, seed), methods=methods, draws=POSE_TRUTH_DRAWS)
        cache.mkdir(parents=True, exist_ok=True)
        for method in methods:
            np.save(files[("binned", method)], binned[method].mean)
            np.save(files[("pose", method)], posed[method])
    return ({method: np.load(files[("binned", method)]) for method in methods},
            {method: np.load(files[("pose", method)]) for method in methods})


def main() -> None:
    import costmodel
    from costmodel.core.robots import get_robot
    from costmodel.model.samples import extract_samples
    from costmodel.sim import generate_terrain, simulate_run, simulate_runs

    if len(sys.argv) < 2:
        sys.exit(__doc__)
    cache = Path(sys.argv[1])
    runs_n, epochs, family = (int(sys.argv[i]) if len(sys.argv) > i else default for i, default in ((2, 4), (3, 8), (4, 0)))
    options = json.loads(sys.argv[5]) if len(sys.argv) > 5 else {}
    settings = Settings()
    models, meta = {}, {}
    for robot in sorted({robot for robot, _ in CASES}):
        profile = get_robot(robot)
        runs = simulate_runs(robot, runs_n, family, size_m=20.0)
        for cost in [cost for r, cost in CASES if r == robot]:
            began, cpu = time.perf_counter(), time.process_time()
            model = costmodel.train(runs, robot=profile, cost=cost, channels=list(profile.channels), epochs=epochs,
                                    seed=0, window=profile.window, **options)
            training = model.card["training"]
            constant = float(extract_samples(runs, channels=profile.channels, window=profile.window,
                                             cost=cost).costs.mean())
            models[(robot, cost)] = (model, constant)
            meta[(robot, cost)] = {"architecture": model.card["architecture"]["id"],
                                   "epochs_run": training.get("epochs_run"), "best_epoch": training.get("best_epoch"),
                                   "fallback": training.get("fallback", {}).get("rule"),
                                   "alpha": training.get("fallback", {}).get("alpha"),
                                   "train_seconds": round(time.perf_counter() - began, 1),
                                   "train_cpu_seconds": round(time.process_time() - cpu, 1)}
            print(f"{robot} {cost}: trained", meta[(robot, cost)], file=sys.stderr, flush=True)
    parts: dict = {case: {} for case in CASES}
    for seed in settings.seeds:
        terrain = generate_terrain(seed, size_m=settings.size_m)
        for robot in sorted({robot for robot, _ in CASES}):
            methods = [cost for r, cost in CASES if r == robot]
            binned, posed = truths(terrain, seed, robot, methods, settings, cache)
            observed, run = mapped(terrain, robot, seed), simulate_run(terrain, robot, seed)
            for cost in methods:
                model, constant = models[(robot, cost)]
                for key, values in squared_errors(model, constant, observed, run, binned[cost], posed).items():
                    parts[(robot, cost)].setdefault(key, []).append(values)
            print(f"terrain {seed} {robot}: scored", file=sys.stderr, flush=True)
    for robot, cost in CASES:
        print(json.dumps({"robot": robot, "cost": cost, "runs": runs_n, "epochs": epochs, "family": family,
                          "options": options, "terrains": list(settings.seeds), **meta[(robot, cost)],
                          **floor_entry(parts[(robot, cost)])}), flush=True)


if __name__ == "__main__":
    main()
