"""Issue 23 round 10 (brief item 2): what an ensemble's members cost on the default 1024² costmap
(bench/costmap.py's ``seconds_1024_default``: ``model.costmap(map)`` with each robot's default
profile and architecture), one member against an ensemble of ``MEMBERS``, interleaved.

    python docs/results/floor_curve/ensemble_costmap.py CACHE [MEMBERS] [ROUNDS]

The members are trained for one epoch on 2 of bench/floor_curve.py's cached training runs (the
weights do not change the time); each round times the single member's and the ensemble's costmap
once each, wall and CPU seconds (this process's threads), and the medians and their ratio are
one JSON line per robot.
"""
import json
import sys
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[3]))   # the repository root
import costmodel
from costmodel.learn.ensembles import train_ensemble
from bench import floor_curve as fc
from bench.costmap import terrain
from bench.timing import timed
from costmodel.core.robots import ROBOTS
from costmodel.core.terrain_map import TerrainMap
from costmodel.sim import generate_terrain, simulate_run

cache = Path(sys.argv[1])
members = int(sys.argv[2]) if len(sys.argv) > 2 else 3
rounds = int(sys.argv[3]) if len(sys.argv) > 3 else 5
big = terrain(1024)


def runs_of(robot: str) -> list:
    if robot in ("scarab2", "spot"):
        return [fc.cached_run(robot, 8 + i, cache)[0] for i in range(2)]
    return [simulate_run(generate_terrain(i, size_m=20.0), robot, i, duration_s=90.0) for i in range(2)]


for robot, profile in ROBOTS.items():
    runs = runs_of(robot)
    single = costmodel.train(runs, robot=robot, cost=profile.default_cost, epochs=1, seed=0)
    ensemble = train_ensemble(runs, robot=robot, cost=profile.default_cost, epochs=1, members=members,
                              workers=1)
    layered = TerrainMap({channel: big.layer(channel) for channel in profile.channels}, big.resolution)
    single.costmap(layered), ensemble.costmap(layered)
    walls, cpus = {"single": [], "ensemble": []}, {"single": [], "ensemble": []}
    for _ in range(rounds):
        for key, model in (("single", single), ("ensemble", ensemble)):
            cpu = time.process_time()
            walls[key].append(timed(lambda m=model: m.costmap(layered))[0])
            cpus[key].append(time.process_time() - cpu)
    med = {key: sorted(values)[len(values) // 2] for key, values in walls.items()}
    cpu_med = {key: sorted(values)[len(values) // 2] for key, values in cpus.items()}
    print(json.dumps({"robot": robot, "cost": profile.default_cost, "architecture": single.card["architecture"]["id"],
                      "members": members, "rounds": rounds, "seconds_single": round(med["single"], 4),
                      f"seconds_ensemble{members}": round(med["ensemble"], 4),
                      "wall_ratio": round(med["ensemble"] / med["single"], 2),
                      "cpu_seconds_single": round(cpu_med["single"], 4),
                      f"cpu_seconds_ensemble{members}": round(cpu_med["ensemble"], 4),
                      "cpu_ratio": round(cpu_med["ensemble"] / cpu_med["single"], 2),
                      "load": open("/proc/loadavg").read().split()[:3]}), flush=True)
