"""bench/dense_ab.py on a tiny map, this tree against itself: one well-formed JSON line whose
figures come from both trees' own processes."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path
from tests.testkit.timing import loaded_limit

ROOT = Path(__file__).resolve().parents[2]


def test_a_tree_against_itself_gives_two_well_formed_runs():
    child = subprocess.run([sys.executable, str(ROOT / "bench" / "dense_ab.py"), "--base", str(ROOT), "--size", "96",
                            "--rounds", "1", "--threads", "1"], capture_output=True, text=True, timeout=loaded_limit(300), cwd=ROOT)
    assert child.returncode == 0, child.stderr[-2000:]
    line = json.loads(child.stdout.strip().splitlines()[-1])
    assert (line["size"], line["threads"], line["rounds"]) == (96, 1, 1)
    for name in ("base", "this"):
        run = line[name]
        assert run["seconds"] > 0 and run["cpu_seconds"] > 0 and run["gflops_matmul"] > 0
        assert 0 < run["frac_of_matmul"] and 0 < run["frac_of_matmul_cpu"]
    assert set(line["this_over_base"]) == {"seconds", "cpu_seconds"}
    assert all(ratio > 0 for ratio in line["this_over_base"].values())
