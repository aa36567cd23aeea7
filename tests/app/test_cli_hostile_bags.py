"""Issue 26's hostile bags through the CLI: ``terrex map import`` on bz2 and lz4 chunks that
inflate to 1–1.5 GiB, and on a definition of 200 000 fields; ``terrex import-bag`` on an MCAP
bag whose zstd chunk inflates beyond what it declares, and on odometry spanning 10⁸ s. Each is
one ``terrex: error: ...`` line, exit status 1, in under 2 s with a peak RSS under 300 MB
(the CLI needed 2.2–3.2 GB, and the 10⁸ s bag ended in a MemoryError traceback)."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import pytest

from tests.testkit import hostile_bags as hb
from tests.testkit.timing import loaded_limit

TERREX = Path(sys.executable).with_name("terrex")
MAX_SECONDS = 2.0
MAX_PEAK_MB = 300.0
# runs the command and prints its exit status, stderr, seconds and peak RSS (MB) as JSON
MEASURE = """
import json, resource, subprocess, sys, time
began = time.perf_counter()
done = subprocess.run(sys.argv[1:], capture_output=True, text=True)
seconds = time.perf_counter() - began
print(json.dumps({"status": done.returncode, "stderr": done.stderr, "seconds": seconds,
                  "peak_mb": resource.getrusage(resource.RUSAGE_CHILDREN).ru_maxrss / 1024}))
"""
BASELINE = [str(TERREX), "--help"]


def measured(*args: str) -> dict:
    out = subprocess.run([sys.executable, "-c", MEASURE, str(TERREX), *args], capture_output=True, text=True,
                         timeout=loaded_limit(600))
    return json.loads(out.stdout)


@pytest.fixture(scope="module")
def bags(tmp_path_factory) -> dict[str, Path]:
    d = tmp_path_factory.mktemp("cli-bags")
    return {"bz2": hb.chunk_bomb_bag(d / "bz2.bag", "bz2", 1536), "lz4": hb.chunk_bomb_bag(d / "lz4.bag", "lz4", 1024),
            "wide": hb.wide_definition_bag(d / "wide.bag", 200_000),
            "zstd": hb.zstd_bomb_mcap(d / "zstd", 64, 1000), "long": hb.long_odometry_bag(d / "long.bag", 1e8),
            "honest": hb.gridmap_bag(d / "honest.bag", compression="bz2")}


def assert_one_error_line(result: dict, *words: str) -> None:
    lines = result["stderr"].strip().splitlines()
    errors = [line for line in lines if line.startswith("terrex: error: ")]
    assert result["status"] == 1 and len(errors) == 1, result
    assert "Traceback" not in result["stderr"] and all(word in errors[0] for word in words), result
    # (the import time of the CLI and its libraries is in both: compare with a start that does nothing)
    start = measured("--help")
    print(f"\n{errors[0][:140]}: {result['seconds']:.2f} s, peak {result['peak_mb']:.0f} MB "
          f"(terrex --help: {start['seconds']:.2f} s, {start['peak_mb']:.0f} MB)")
    # Time on a loaded machine: the CLI's import time (in both) stretches with the load, so the
    # bound scales with the start measured just now; it catches a bomb that inflates (26 s and more
    # before the bound), not the idle 2 s target (measured and reported in docs/performance.md).
    # The memory bound holds under any load.
    assert result["seconds"] < MAX_SECONDS + 2 * start["seconds"] and result["peak_mb"] < MAX_PEAK_MB, result


@pytest.mark.parametrize("name, words", [
    ("bz2", ["bz2 chunk", "decompression bomb"]),
    ("lz4", ["lz4 chunk", "decompression bomb"]),
    ("wide", ["the message definition of /grid_map", "more than"]),
])
def test_map_import_refuses_a_hostile_bag(bags, tmp_path, name, words):
    assert_one_error_line(measured("map", "import", str(bags[name]), "--out", str(tmp_path / "map.h5")), *words)
    assert not (tmp_path / "map.h5").exists()


def test_map_import_reads_an_honest_compressed_bag(bags, tmp_path):
    result = measured("map", "import", str(bags["honest"]), "--out", str(tmp_path / "map.h5"))
    assert result["status"] == 0 and (tmp_path / "map.h5").is_file(), result


def test_import_bag_refuses_an_mcap_zstd_bomb(bags, tmp_path):
    terrain = tmp_path / "terrain.h5"
    from costmodel import write_map

    write_map(terrain, hb.small_map())
    assert_one_error_line(measured("import-bag", str(bags["zstd"]), "--robot", "scarab2", "--map-file", str(terrain),
                                   "--out", str(tmp_path / "runs")), "zstd: an MCAP chunk (zstd)", "decompression bomb")


def test_import_bag_refuses_odometry_spanning_1e8_seconds(bags, tmp_path):
    assert_one_error_line(measured("import-bag", str(bags["long"]), "--robot", "scarab2", "--out", str(tmp_path / "r")),
                          "spans 1e+08 s", "poses budget", "TERREX_MAX_POSES")
