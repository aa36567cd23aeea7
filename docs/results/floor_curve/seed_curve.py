"""The demo seed's training (app/seed.py: simulate_runs(robot, n, 0, 20 m), costmodel.train as
app/worker.run_train calls it: the profile's window, `epochs`, seed 0) at several sizes: wall
seconds of simulating and training, and floor_gap on bench/floor_curve.py's validation runs
(bench/paths.py training terrains 0 .. VAL-1; never the bench's test seeds). One JSON line per
(size, epochs).

    python docs/results/floor_curve/seed_curve.py ROBOT SIZES EPOCHS CACHE [VAL]   e.g. scarab2 4,8,16 8,30 /tmp/cache 8
(VAL validation runs 0 .. VAL-1, default 4; with 8 also each fold of 4 alone)
"""
import json
import sys
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[3]))
from bench import floor_curve  # after the sys.path line above


def main() -> None:
    import costmodel
    from costmodel.core.robots import get_robot
    from costmodel.model.samples import extract_samples
    from costmodel.sim import simulate_runs

    if len(sys.argv) < 5:
        sys.exit(__doc__)
    robot, sizes, epoch_list, cache = sys.argv[1], sys.argv[2], sys.argv[3], Path(sys.argv[4])
    profile = get_robot(robot)
    cost = profile.default_cost
    val = int(sys.argv[5]) if len(sys.argv) > 5 else 4
    validation = [floor_curve.cached_run(robot, i, cache, truth_of=cost) for i in range(val)]
    for size in [int(s) for s in sizes.split(",")]:
        began = time.perf_counter()
        runs = simulate_runs(robot, size, 0, size_m=20.0)
        simulate_s = time.perf_counter() - began
        constant = float(extract_samples(runs, channels=profile.channels, window=profile.window,
                                         cost=cost).costs.mean())
        baseline = floor_curve.linear_baseline(runs, cost)
        for epochs in [int(e) for e in epoch_list.split(",")]:
            began = time.perf_counter()
            model = costmodel.train(runs, robot=profile, cost=cost, channels=list(profile.channels),
                                    epochs=epochs, seed=0, window=profile.window)
            train_s = time.perf_counter() - began
            training = model.card["training"]
            record = {"robot": robot, "cost": cost, "runs": size, "epochs": epochs,
                      "architecture": model.card["architecture"]["id"], "simulate_seconds": round(simulate_s, 1),
                      "train_seconds": round(train_s, 1), "epochs_run": training.get("epochs_run"),
                      "best_epoch": training.get("best_epoch"),
                      "alpha": training.get("fallback", {}).get("alpha"),
                      **floor_curve.gaps(model, baseline, constant, validation, cost)}
            if val > 4:
                record["folds"] = [floor_curve.gaps(model, baseline, constant, validation[k:k + 4], cost)["floor_gap"]
                                   for k in range(0, val, 4)]
            print(json.dumps(record), flush=True)


if __name__ == "__main__":
    main()
