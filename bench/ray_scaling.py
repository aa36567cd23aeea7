"""Trainings on Ray against the process pool, and Ray's training rate with 1 and 2 workers.

    python bench/ray_scaling.py --json [--part overhead|rate|all] [--reps 2] [--rate-trainings 8]

``overhead``: quick Table 1's trainings (its pool simulated once and copied into a fresh,
empty cache for every run), through the process pool (2 workers, what ``terrex experiment
--workers 2`` uses) and through a local Ray instance with 2 CPUs (``--ray``), interleaved
(pool, Ray, pool, Ray, ...): the wall time of the runner for each, and Ray's over the pool's;
every model of every run is compared with the first pool run's (weights and test scores,
byte for byte). Ray's start is timed apart (it is paid once per command).

``rate``: K trainings of one size without a teacher from the full Table 1's scenario 0 (full
size: 300 epochs), through a local Ray instance with 1 CPU, one with 2 CPUs and the process
pool with 2 workers, interleaved, each run with a fresh cache: trainings per minute, the
speed-up of Ray's second worker, and Ray against the pool at 2 workers.

Prints ONE JSON line (with the load average before and after each part).
"""

from __future__ import annotations

import argparse
import json
import os
import resource
import shutil
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from costmodel import write_run  # noqa: E402 - after the sys.path line above
from costmodel.experiments.experiment import pools_of  # noqa: E402 - after the sys.path line above
from costmodel.experiments.training_plan import plan_trainings  # noqa: E402 - after the sys.path line above
from costmodel.experiments.pools import PoolSpec, simulate_pool_run  # noqa: E402 - after the sys.path line above
from costmodel.experiments.protocols import get_protocol  # noqa: E402 - after the sys.path line above
from costmodel.experiments.ray_executor import RayExecutor  # noqa: E402 - after the sys.path line above
from costmodel.experiments.runner import run_tasks  # noqa: E402 - after the sys.path line above
from costmodel.experiments.scenarios import draw_scenarios  # noqa: E402 - after the sys.path line above
from costmodel.experiments.tasks import RESULT_FILE, model_dir  # noqa: E402 - after the sys.path line above
from costmodel.learn.ray_support import connect  # noqa: E402 - after the sys.path line above


def load() -> list[float]:
    return [round(value, 2) for value in os.getloadavg()]


def tree_cpu_s() -> float:
    """CPU seconds used so far by this process and everything it started (the pool's workers,
    a local Ray instance and its workers), the ended ones included. On a shared machine the
    wall time says how much of the CPU the others left; this says how much work a run is."""
    ticks = os.sysconf("SC_CLK_TCK")
    parents, used = {}, {}
    for entry in os.listdir("/proc"):
        if entry.isdigit():
            try:
                fields = Path(f"/proc/{entry}/stat").read_text().rsplit(")", 1)[1].split()
            except OSError:
                continue
            parents[int(entry)], used[int(entry)] = int(fields[1]), (int(fields[11]) + int(fields[12])) / ticks
    me, total = os.getpid(), 0.0
    for pid, seconds in used.items():
        up = parents.get(pid)
        while up not in (None, 0, 1, me):
            up = parents.get(up)
        if up == me:
            total += seconds
    for who in (resource.RUSAGE_SELF, resource.RUSAGE_CHILDREN):
        usage = resource.getrusage(who)
        total += usage.ru_utime + usage.ru_stime
    return total


def outputs(cache: Path, keys) -> dict[str, tuple[bytes, str]]:
    """Each training's weights and test scores (its result without the wall time)."""
    found = {}
    for key in keys:
        result = json.loads((model_dir(cache, key) / RESULT_FILE).read_text())
        result.pop("seconds")
        found[key] = ((model_dir(cache, key) / "model.safetensors").read_bytes(), json.dumps(result, sort_keys=True))
    return found


def timed_run(tasks, cache: Path, base: Path, **how) -> tuple[float, float]:
    """Wall and CPU seconds of the runner over ``tasks`` in a fresh ``cache`` (pools copied in)."""
    shutil.copytree(base / "pools", cache / "pools")
    started, cpu = time.perf_counter(), tree_cpu_s()
    run_tasks(tasks, cache, show=False, **how)
    return time.perf_counter() - started, tree_cpu_s() - cpu


def overhead(work: Path, reps: int) -> dict:
    protocol = get_protocol("table1", preset="quick")
    base = work / "base"
    tasks, _ = plan_trainings(protocol, draw_scenarios(protocol, pools_of(protocol, base, ROOT)), base)
    before = load()
    started = time.perf_counter()
    session = connect("local", num_cpus=2)
    start_s = time.perf_counter() - started
    seconds = {"pool": [], "ray": []}
    cpu = {"pool": [], "ray": []}
    reference, identical = None, True
    with session:
        for rep in range(reps):
            for name in ("pool", "ray"):
                cache = work / f"{name}-{rep}"
                # a new executor per run, as a new process pool per run: each is shut down after it
                how = {"workers": 2} if name == "pool" else {"executor": RayExecutor(session)}
                wall, used = timed_run(tasks, cache, base, **how)
                seconds[name].append(round(wall, 2))
                cpu[name].append(round(used, 2))
                found = outputs(cache, tasks)
                reference = reference or found
                identical = identical and found == reference
    pool, ray = sum(seconds["pool"]), sum(seconds["ray"])
    return {"protocol": "table1 --quick", "trainings": len(tasks), "seconds": seconds, "cpu_seconds": cpu,
            "ray_over_pool": round(ray / pool, 3), "ray_over_pool_cpu": round(sum(cpu["ray"]) / sum(cpu["pool"]), 3),
            "ray_start_s": round(start_s, 2),
            "identical_to_first_pool_run": identical, "load_before": before, "load_after": load()}


def full_table1_tasks(base: Path, count: int):
    """``count`` trainings of one size without a teacher from full Table 1's scenario 0 (the
    largest group of equal weight, so that one and two workers get the same balance), with
    only the pool runs they read simulated into ``base``."""
    protocol = get_protocol("table1")
    spec: PoolSpec = protocol.pools["scarab2"]
    folder = spec.folder(base)
    pools = {"scarab2": [folder / f"run_{index:03d}.h5" for index in range(spec.runs)]}
    tasks, _ = plan_trainings(protocol, draw_scenarios(protocol, pools)[:1], base)
    by_weight: dict[float, list[str]] = {}
    for key in sorted(tasks):
        if not tasks[key].deps:
            by_weight.setdefault(tasks[key].weight, []).append(key)
    chosen = {key: tasks[key] for key in max(by_weight.values(), key=len)[:count]}
    for relative in sorted({path for task in chosen.values() for path in task.spec["runs"] + task.spec["test"]}):
        path = base / relative
        if not path.is_file():
            write_run(path, simulate_pool_run(spec, int(path.stem.split("_")[1])))
    return chosen


def rate(work: Path, count: int, reps: int) -> dict:
    """Ray with 1 CPU, Ray with 2 CPUs and the process pool with 2 workers, interleaved
    ``reps`` times (the machine's other load varies: each setting sees the same mix)."""
    base = work / "base-full"
    tasks = full_table1_tasks(base, count)
    runs = {"ray_1": [], "ray_2": [], "pool_2": []}
    reference, identical = None, True
    for rep in range(reps):
        for name in runs:
            before = load()
            cache = work / f"rate-{name}-{rep}"
            if name == "pool_2":
                seconds, cpu = timed_run(tasks, cache, base, workers=2)
            else:
                with connect("local", num_cpus=int(name[-1])) as session:
                    seconds, cpu = timed_run(tasks, cache, base, executor=RayExecutor(session))
            found = outputs(cache, tasks)
            reference = reference or found
            identical = identical and found == reference
            per_training = [json.loads((model_dir(cache, key) / RESULT_FILE).read_text())["seconds"] for key in tasks]
            runs[name].append({"seconds": round(seconds, 2), "cpu_seconds": round(cpu, 2),
                               "mean_training_s": round(sum(per_training) / len(tasks), 2),
                               "load_before": before, "load_after": load()})
    out = {"protocol": "table1 (full), scenario 0", "trainings": len(tasks), "epochs": 300,
           "runs_per_training": len(next(iter(tasks.values())).spec["runs"]), "runs": runs,
           "identical_everywhere": identical}
    for name, done in runs.items():
        out[f"{name}_trainings_per_minute"] = round(60 * len(tasks) * len(done) / sum(r["seconds"] for r in done), 2)
        out[f"{name}_cpu_seconds_per_training"] = round(sum(r["cpu_seconds"] for r in done) / (len(tasks) * len(done)), 2)
    out["speedup_ray_2_over_1"] = round(out["ray_2_trainings_per_minute"] / out["ray_1_trainings_per_minute"], 3)
    out["ray_2_over_pool_2_seconds"] = round(out["pool_2_trainings_per_minute"] / out["ray_2_trainings_per_minute"], 3)
    return out


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--json", action="store_true", help="print the JSON line (the default output anyway)")
    parser.add_argument("--part", choices=("overhead", "rate", "all"), default="all")
    parser.add_argument("--reps", type=int, default=2, help="interleaved repetitions of each setting (default 2)")
    parser.add_argument("--rate-trainings", type=int, default=4, help="rate: full-size trainings (default 4)")
    parser.add_argument("--work", type=Path, help="scratch folder (default: a temporary one)")
    args = parser.parse_args()
    work = args.work or Path(tempfile.mkdtemp(prefix="terrex-ray-bench-"))
    line = {"bench": "ray_scaling", "cpus": os.cpu_count()}
    if args.part in ("overhead", "all"):
        line["overhead"] = overhead(work, args.reps)
    if args.part in ("rate", "all"):
        line["rate"] = rate(work, args.rate_trainings, args.reps)
    print(json.dumps(line))
    if args.work is None:
        shutil.rmtree(work, ignore_errors=True)


if __name__ == "__main__":
    main()
