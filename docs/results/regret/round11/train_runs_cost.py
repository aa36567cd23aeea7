"""TRAIN_RUNS 20 against 64 for bench/paths.py's scarab2 difference model: simulation, model and
classifier training seconds (wall and this process's CPU) side by side in one process; the 64 runs
are simulated once and runs 0 … 19 of them are the 20-run bench's.

    OMP_NUM_THREADS=1 nice -n 10 python docs/results/regret/round11/train_runs_cost.py CACHE > train_runs_cost.json

CACHE: bench/paths.py's ``--cache`` folder; the 64-run model and classifier are stored there (the
20-run ones are trained afresh, not stored)."""
import json
import os
import sys
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[4]))
import bench.path_models as path_models
from bench.stuck_paths import train_classifiers


def log(text: str) -> None:
    print(time.strftime("%H:%M:%S"), text, file=sys.stderr, flush=True)


def main() -> None:
    cache = Path(sys.argv[1])
    began, cpu = time.perf_counter(), time.process_time()
    runs = path_models.training_runs("scarab2", path_models.Settings(train_runs=64))
    out: dict = {"simulate_64": {"seconds": time.perf_counter() - began, "cpu": time.process_time() - cpu}}
    log(json.dumps(out))
    path_models.training_runs = lambda robot, settings: runs[:settings.train_runs]   # simulated once
    for count, store in ((20, None), (64, cache)):
        settings = path_models.Settings(members=1, cases=(("scarab2", "difference"),), train_runs=count)
        load, cpu = os.getloadavg()[0], time.process_time()
        model_seconds = path_models.train_models(settings, store, log)[("scarab2", "difference")][2]
        model_cpu, cpu = time.process_time() - cpu, time.process_time()
        classifier_seconds = train_classifiers(settings, ["scarab2"], lambda robot, n=count: runs[:n], store, log)
        out[str(count)] = {"model_seconds": model_seconds, "model_cpu": model_cpu,
                           "classifier_seconds": classifier_seconds["scarab2"][1],
                           "classifier_cpu": time.process_time() - cpu, "load_at_start": load,
                           "load_at_end": os.getloadavg()[0]}
        log(json.dumps(out[str(count)]))
    print(json.dumps(out))


if __name__ == "__main__":
    main()
