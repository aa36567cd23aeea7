"""Round 14: what the derived relief layer (costmodel.model.derived) costs a 1024² costmap:
relief_layer alone, and a heading-aware costmap of scarab2's design (window 14, M = 2, reach 3;
untrained, tests/testkit/heading.py) with and without the relief channel, in interleaved rounds
after a warm-up; the least of 3 rounds each, with the load. One JSON line.

    python docs/results/floor_curve/relief_cost.py
"""

from __future__ import annotations

import json
import os
import sys
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[3]))

from costmodel.model.derived import RELIEF, relief_layer
from tests.testkit.heading import random_heading_model, random_map

ROUNDS = 3


def main() -> None:
    terrain = random_map((1024, 1024), seed=2)
    plain = random_heading_model(window=14, harmonics=2, reach=3)
    relief = random_heading_model(window=14, harmonics=2, reach=3, channels=["elevation", "a", "b", RELIEF])
    calls = {"costmap_plain": lambda: plain.costmap(terrain),
             "relief_layer": lambda: relief_layer(terrain.layer("elevation"), terrain.resolution),
             "costmap_relief": lambda: relief.costmap(terrain)}
    plain.costmap(terrain)
    relief.costmap(terrain)          # warm-up: kernels compiled, tile buffers held
    times: dict[str, list[float]] = {name: [] for name in calls}
    for _ in range(ROUNDS):
        for name, call in calls.items():
            began = time.perf_counter()
            call()
            times[name].append(time.perf_counter() - began)
    best = {name: min(values) for name, values in times.items()}
    print(json.dumps({"map": [1024, 1024], "rounds": ROUNDS, "seconds_min": best, "seconds_all": times,
                      "relief_over_plain": best["costmap_relief"] / best["costmap_plain"],
                      "loadavg": Path("/proc/loadavg").read_text().split()[:3],
                      "omp_threads": os.environ.get("OMP_NUM_THREADS")}))


if __name__ == "__main__":
    main()
