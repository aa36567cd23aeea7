"""bench/dense_layers.py on a tiny map: one well-formed JSON line, every step of the tile timed
on one thread and two, the linear layers against their same-shape matmuls."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

from costmodel.model.dense_kernels import FUSED_STEPS
from tests.testkit.timing import loaded_limit

ROOT = Path(__file__).resolve().parents[2]


def test_a_tiny_map_gives_every_step_on_one_thread_and_two():
    child = subprocess.run([sys.executable, str(ROOT / "bench" / "dense_layers.py"), "--size", "96", "--rounds", "1"],
                           capture_output=True, text=True, timeout=loaded_limit(300), cwd=ROOT)
    assert child.returncode == 0, child.stderr[-2000:]
    line = json.loads(child.stdout.strip().splitlines()[-1])
    for name in ("one", "two"):
        run = line[name]
        assert tuple(run["steps"]) == FUSED_STEPS
        assert abs(sum(step["share"] for step in run["steps"].values()) - 1) < 0.05
        for layer in ("conv1", "conv2", "dense1"):
            step = run["steps"][layer]
            assert step["gflops"] > 0 and step["same_shape_gflops"] > 0 and step["of_matmul"] > 0
        assert run["tile_of_matmul"] > 0 and run["costmap_of_matmul"] > 0 and 0 < run["tiles_share"]
