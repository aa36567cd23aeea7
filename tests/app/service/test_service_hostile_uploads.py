"""Issue 26's hostile and unlucky uploads other than bags, against a real ``terrex serve``:
images that declare more than they hold, chunk layouts far larger than their data, run files
with non-finite times, positions or costs, millions of declared poses or names of 20 MB. Each
is a 4xx naming the input and the field within 2 s, with the server and its parse workers
under 300 MB of growth and liveness under 50 ms p99 during it, and nothing is stored; what is
legitimate (NaN costs, a large RGBA image) is stored, with memory within 4 x its decoded size."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from tests.testkit import hostile_files as hf
from tests.testkit import hostile_uploads as hu
from tests.testkit.measured import Server, assert_in_time, assert_refused, measure, serving


@pytest.fixture(scope="module")
def server(tmp_path_factory):
    # no compute worker processes: these requests are uploads, parsed in the parse workers (whose
    # memory is measured), and never reach one; each costs its start (forkserver, torch, models);
    # nothing here plans: the planner's kernels are left to first use (TERREX_WARM_UP=0)
    with serving(tmp_path_factory.mktemp("hostile-uploads") / "data", compute_workers=False, warm_up=False) as server:
        yield server


def post_map(path: Path, **fields):
    files = {"file": (path.name, path.read_bytes(), "application/octet-stream")}
    return lambda client: client.post("/v1/maps", files=files, data=fields)


def post_runs(*paths: Path):
    files = [("file", (path.name, path.read_bytes(), "application/x-hdf5")) for path in paths]
    return lambda client: client.post("/v1/datasets", files=files)


def listing(server: Server, what: str) -> list[dict]:
    with server.client() as client:
        response = client.get(f"/v1/{what}")
        assert response.status_code == 200 and len(response.content) < 1 << 20
        return response.json()[what]


def test_a_truncated_png_is_refused(server, tmp_path):
    path = hf.png(tmp_path / "tiny.png", 4096, 4096, rows=3)
    assert path.stat().st_size == 92  # issue 26: this PNG was stored as 16.7 M zero heights
    assert_refused(measure(server, post_map(path, resolution="0.1")), 422, "tiny.png", "truncated PNG",
                   "4096 x 4096")
    assert listing(server, "maps") == []


def test_a_large_rgba_png_costs_a_small_multiple_of_its_decoded_size(server, tmp_path):
    path = hf.png(tmp_path / "rgba.png", 4096, 4096, colour=6)  # 65 KB
    measured = measure(server, post_map(path, resolution="0.1"))
    assert measured.response.status_code == 201, measured.response.text
    assert measured.response.json()["shape"] == [4096, 4096]
    decoded_mb = 4096 * 4096 * 4 / 2**20  # RGBA bytes (and the map's float32 heights): 64 MiB
    assert measured.server_mb < 4 * decoded_mb and measured.worker_mb < 4 * decoded_mb, measured.line()
    # Accepted, not refused: decoding, the heights, the digest and the HDF5 write of 64 MiB are
    # about a second of CPU idle (4.6 s at load 14-21; over 2 s once beside two busy loops
    # started with the suite, before the load average had caught up): a 6 s hang guard, the
    # 2 s target being the refusals'.
    assert_in_time(measured, max_seconds=6.0)


def test_a_small_map_in_huge_chunks_is_refused(server, tmp_path):
    path = hu.chunked_map_h5(tmp_path / "chunky.h5")
    assert_refused(measure(server, post_map(path)), 422, "chunky.h5", "declares chunks of 4096 x 4096")


@pytest.mark.parametrize("dataset, index, value, words", [
    ("trajectory/t", -1, np.inf, ["/trajectory/t must be finite"]),
    ("trajectory/t", 3, np.nan, ["/trajectory/t must be finite"]),
    ("trajectory/x", 5, np.inf, ["trajectory field 'x'", "inf at pose 5"]),
    ("trajectory/x", 5, np.nan, ["trajectory field 'x'", "nan at pose 5"]),
    ("trajectory/y", 0, 1e300, ["trajectory field 'y'", "within ±1e+09"]),
    ("trajectory/pitch", 7, -np.inf, ["trajectory field 'pitch'", "-inf at pose 7"]),
    ("trajectory/v_cmd", 2, np.nan, ["trajectory field 'v_cmd'"]),
    ("costs/angle", 4, np.inf, ["cost 'angle'", "inf at pose 4"]),
    ("costs/angle", 4, -np.inf, ["cost 'angle'", "-inf at pose 4"]),
], ids=["t-ends-inf", "t-nan", "x-inf", "x-nan", "y-far", "pitch-inf", "v_cmd-nan", "cost-inf", "cost-minus-inf"])
def test_a_run_file_that_is_not_finite_is_refused_and_nothing_is_stored(server, tmp_path, dataset, index, value,
                                                                         words):
    bad = hu.changed_run(tmp_path / "bad.h5", dataset, index, value)
    good = hu.run_file(tmp_path / "good.h5", seed=1)
    assert_refused(measure(server, post_runs(good, bad)), 422, "bad.h5", *words)
    assert listing(server, "datasets") == []  # not even the good file of the same request


def test_unknown_costs_are_nan_and_accepted(server, tmp_path):
    path = hu.changed_run(tmp_path / "unknown.h5", "costs/angle", 4, np.nan)
    measured = measure(server, post_runs(path))
    assert measured.response.status_code == 201, measured.response.text
    assert_in_time(measured)
    with server.client() as client:
        assert client.delete(f"/v1/datasets/{measured.response.json()['datasets'][0]['id']}").status_code == 204


def test_a_run_of_millions_of_declared_poses_is_refused(server, tmp_path):
    path = hu.many_poses_run(tmp_path / "long.h5", 7_400_000)
    assert_refused(measure(server, post_runs(path)), 413, "long.h5", "7.4e+06 poses exceed the poses budget",
                   "TERREX_MAX_POSES")


@pytest.mark.parametrize("name, length, words", [
    ("robot", 20 * 2**20, ["robot must have 1 to 64 characters"]),
    ("area", 100_000, ["area must have 0 to 256 characters"]),
    ("source", 10_000, ["source must have 0 to 4096 characters"]),
])
def test_run_file_text_is_bounded(server, tmp_path, name, length, words):
    path = hu.long_attribute_run(tmp_path / f"long-{name}.h5", name, length)
    assert_refused(measure(server, post_runs(path)), 422, f"long-{name}.h5", *words)
    assert listing(server, "datasets") == []


def test_text_with_control_characters_is_refused(server, tmp_path):
    path = hu.run_file(tmp_path / "newline.h5")
    import h5py

    with h5py.File(path, "a") as handle:
        handle.attrs["area"] = "hall\nroom"
    assert_refused(measure(server, post_runs(path)), 422, "area", "control character U+000A")
    long_name = {"file": ("n" * 300 + ".h5", hu.run_file(tmp_path / "fine.h5").read_bytes(), "application/x-hdf5")}
    assert_refused(measure(server, lambda client: client.post("/v1/datasets", files=long_name)), 422,
                   "the file name must have 0 to 256 characters")
