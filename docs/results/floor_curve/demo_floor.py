"""``floor_gap`` on bench/paths.py's *test* terrains (seeds 1401-1406, 12 m; each terrain's 90 s
test run, as the bench drives it) for models trained as the product's demo models are
(app/seed.py ``SeedConfig``: ``simulate_runs(robot, RUNS, FAMILY, size_m=20)``, ``costmodel.train``
with the default recipe, the profile's window, ``EPOCHS`` epochs, seed 0, as
app/worker.run_train calls it), scored as bench/floor_curve.py scores its validation runs
(:func:`bench.floor_curve.gaps`: the floor is the truth at each pose's own yaw, 16 draws — the
bench's ``floor_gap_pose`` — beside the constant and the fitted linear geometric baseline). A
measurement, not a choice: nothing is chosen on these terrains. One JSON line per case.

    python docs/results/floor_curve/demo_floor.py CACHE [RUNS [EPOCHS [FAMILY [OPTIONS_JSON [CASES]]]]]
    (defaults: 4 runs, 8 epochs, family 0 — the demo's; every case of CASES below, or e.g.
    scarab2:velocity; family 1400 with 20 runs and 300 epochs is bench/paths.py's own training)

``CACHE`` keeps each test run's pose truth (deterministic for its seed), so that a second
model set is scored without recomputing it.
"""
import json
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[3]))
from bench import floor_curve  # after the sys.path line above
from bench.path_models import DEFAULT_SEEDS, Settings

CASES = (("scarab2", "velocity"), ("scarab2", "slope"), ("spot", "angle"))


def test_runs(robot: str, methods: list[str], cache: Path) -> list:
    """``(run, {method: truth at each pose})`` of each test terrain's run, the truth from ``cache``
    when there."""
    from costmodel.io.npyfile import read_stored_npy
    from costmodel.sim import generate_terrain, simulate_run
    from costmodel.sim.truth import pose_truth

    out = []
    for seed in DEFAULT_SEEDS:
        terrain = generate_terrain(seed, size_m=Settings().size_m)
        run = simulate_run(terrain, robot, seed)
        files = {method: cache / f"{seed}-{robot}-{method}.npy" for method in methods}
        if not all(path.exists() for path in files.values()):
            truth = pose_truth(terrain, run, methods=methods, draws=floor_curve.POSE_TRUTH_DRAWS)
            cache.mkdir(parents=True, exist_ok=True)
            for method in methods:
                np.save(files[method], truth[method])
        # checked as bench/floor_curve.py reads its truth cache: one value per pose, nothing more
        out.append((run, {method: read_stored_npy(files[method], (len(run.trajectory),)) for method in methods}))
        print(f"terrain {seed} {robot}: test run and truth", file=sys.stderr, flush=True)
    return out


def main() -> None:
    import costmodel
    from costmodel.core.robots import get_robot
    from costmodel.model.samples import extract_samples
    from costmodel.sim import simulate_runs

    if len(sys.argv) < 2:
        sys.exit(__doc__)
    cache = Path(sys.argv[1])
    runs_n, epochs, family = (int(sys.argv[i]) if len(sys.argv) > i else default for i, default in ((2, 4), (3, 8), (4, 0)))
    options = json.loads(sys.argv[5]) if len(sys.argv) > 5 else {}
    cases = [tuple(case.split(":", 1)) for case in sys.argv[6].split(",")] if len(sys.argv) > 6 else CASES
    for robot in sorted({robot for robot, _ in cases}):
        profile = get_robot(robot)
        methods = [cost for r, cost in cases if r == robot]
        validation = test_runs(robot, methods, cache)
        runs = simulate_runs(robot, runs_n, family, size_m=20.0)
        for cost in methods:
            began, cpu = time.perf_counter(), time.process_time()
            model = costmodel.train(runs, robot=profile, cost=cost, channels=list(profile.channels), epochs=epochs,
                                    seed=0, window=profile.window, **options)
            seconds, cpu_seconds = time.perf_counter() - began, time.process_time() - cpu
            training = model.card["training"]
            constant = float(extract_samples(runs, channels=profile.channels, window=profile.window,
                                             cost=cost).costs.mean())
            print(json.dumps({"robot": robot, "cost": cost, "runs": runs_n, "epochs": epochs, "family": family,
                              "options": options, "terrains": list(DEFAULT_SEEDS),
                              "architecture": model.card["architecture"]["id"],
                              "epochs_run": training.get("epochs_run"), "best_epoch": training.get("best_epoch"),
                              "fallback": training.get("fallback", {}).get("rule"),
                              "alpha": training.get("fallback", {}).get("alpha"),
                              "train_seconds": round(seconds, 1), "train_cpu_seconds": round(cpu_seconds, 1),
                              **floor_curve.gaps(model, floor_curve.linear_baseline(runs, cost), constant, validation,
                                                 cost)}), flush=True)


if __name__ == "__main__":
    main()
