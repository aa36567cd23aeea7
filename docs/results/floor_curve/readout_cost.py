"""Round 15: what the relief readout (``FourierArchitecture.relief_readout``) costs a 1024² costmap,
beside the default's: bench/costmap.py's ``oriented_k16_over_unoriented`` and ``_k64_`` (the
heading-aware costmap, ``heading="min"`` over K bins, over the unoriented ``terrex-cnn-v1`` costmap
of scarab2's 8-cell map-frame window) for scarab2's heading-aware design (window 14, M = 2, reach
3; untrained, tests/testkit/heading.py) without the relief layer (the default), with it as a
channel (round 14's option), with it and the readout into dense2, and with the readout alone into
dense1 (``relief_trunk`` false: the variant taken to 64 runs). Interleaved rounds after a warm-up;
medians of wall and process CPU seconds, with the load. One JSON line.

    python docs/results/floor_curve/readout_cost.py [ROUNDS]
"""

from __future__ import annotations

import json
import statistics
import sys
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[3]))

from bench.untrained import untrained_model
from costmodel.model.derived import RELIEF
from tests.testkit.heading import CHANNELS, random_heading_model, random_map

READOUT = (0.025, 0.05, 0.1)


def main() -> None:
    rounds = int(sys.argv[1]) if len(sys.argv) > 1 else 5
    terrain = random_map((1024, 1024), seed=2)
    unoriented = untrained_model("scarab2", CHANNELS, 8)
    models = {"default": random_heading_model(window=14, harmonics=2, reach=3),
              "relief": random_heading_model(window=14, harmonics=2, reach=3, channels=[*CHANNELS, RELIEF]),
              "readout": random_heading_model(window=14, harmonics=2, reach=3, channels=[*CHANNELS, RELIEF],
                                              relief_readout=READOUT),
              "readout_alone_dense1": random_heading_model(window=14, harmonics=2, reach=3,
                                                           channels=[*CHANNELS, RELIEF], relief_readout=READOUT,
                                                           relief_into="dense1", relief_trunk=False)}
    calls = {"unoriented": lambda: unoriented.costmap(terrain)}
    for name, model in models.items():
        for count in (16, 64):
            calls[f"{name}_k{count}"] = lambda model=model, count=count: model.costmap(terrain, headings=count)
    for call in calls.values():          # warm-up: kernels compiled, tile buffers held
        call()
    wall: dict[str, list[float]] = {name: [] for name in calls}
    cpu: dict[str, list[float]] = {name: [] for name in calls}
    loads = [Path("/proc/loadavg").read_text().split()[0]]
    for _ in range(rounds):
        for name, call in calls.items():
            began, began_cpu = time.perf_counter(), time.process_time()
            call()
            wall[name].append(time.perf_counter() - began)
            cpu[name].append(time.process_time() - began_cpu)
        loads.append(Path("/proc/loadavg").read_text().split()[0])
    median = {name: statistics.median(values) for name, values in wall.items()}
    median_cpu = {name: statistics.median(values) for name, values in cpu.items()}
    ratios = {f"{name}_k{count}_over_unoriented": median[f"{name}_k{count}"] / median["unoriented"]
              for name in models for count in (16, 64)}
    ratios_cpu = {key: median_cpu[key.removesuffix("_over_unoriented")] / median_cpu["unoriented"]
                  for key in ratios}
    print(json.dumps({"map": [1024, 1024], "rounds": rounds, "seconds_median": median, "cpu_seconds_median": median_cpu,
                      "ratios_wall": ratios, "ratios_cpu": ratios_cpu, "loadavg_1min": loads}))


if __name__ == "__main__":
    main()
