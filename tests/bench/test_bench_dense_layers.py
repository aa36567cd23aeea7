"""bench/dense_layers.py on a tiny map: one well-formed JSON line, every step of the tile timed
on one thread and two, the steps holding the linear layers against their same-shape matmuls."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

from costmodel.model.dense_gemm import sgemm_address
from costmodel.model.dense_kernels import FUSED_STEPS, STRIP_STEPS
from tests.testkit.timing import loaded_limit

ROOT = Path(__file__).resolve().parents[2]


def test_a_tiny_map_gives_every_step_on_one_thread_and_two():
    child = subprocess.run([sys.executable, str(ROOT / "bench" / "dense_layers.py"), "--size", "96", "--rounds", "1"],
                           capture_output=True, text=True, timeout=loaded_limit(300), cwd=ROOT)
    assert child.returncode == 0, child.stderr[-2000:]
    line = json.loads(child.stdout.strip().splitlines()[-1])
    # the tiles run conv2 and dense1 in L2 strips where torch's library exports SGEMM
    expected = STRIP_STEPS if sgemm_address() is not None else FUSED_STEPS
    for name in ("one", "two"):
        run = line[name]
        assert tuple(run["steps"]) == expected
        assert abs(sum(step["share"] for step in run["steps"].values()) - 1) < 0.05
        linear = [step for step in expected if {"conv1", "conv2", "dense1"} & set(step.split("_"))]
        assert {layer for step in linear for layer in step.split("_")} >= {"conv1", "conv2", "dense1"}
        for step_name in linear:
            step = run["steps"][step_name]
            assert step["gflops"] > 0 and step["same_shape_gflops"] > 0 and step["of_matmul"] > 0
        assert run["tile_of_matmul"] > 0 and run["costmap_of_matmul"] > 0 and 0 < run["tiles_share"]
