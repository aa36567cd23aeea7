"""The real CLI on bad and good map/run inputs: one clear error line, or the files it promises."""

import csv
import json
import os
import subprocess
import sys
from pathlib import Path

import h5py
import numpy as np
import pytest

from app.cli.main import main
from tests.testkit.data import shared_data
from costmodel import TerrainMap, read_map, read_run, write_map
from costmodel.datasets.pioneer import pioneer_run, read_heightmap
from costmodel.io.importers import resample_max
from tests.testkit.timing import loaded_limit

REPO = Path(__file__).resolve().parents[2]
PNG_SIGNATURE = b"\x89PNG\r\n\x1a\n"


def run_cli(capsys, *args):
    status = main([str(a) for a in args])
    out, err = capsys.readouterr()
    return status, out, err


def assert_one_error_line(capsys, *args, match: str) -> str:
    status, _, err = run_cli(capsys, *args)
    lines = err.strip().splitlines()
    assert status != 0
    assert len(lines) == 1, err
    assert lines[0].startswith("terrex: error: ") and match in lines[0], lines[0]
    assert "Traceback" not in err
    return lines[0]


def small_map(path, elevation=None):
    elevation = np.arange(12, dtype=np.float32).reshape(3, 4) if elevation is None else elevation
    return write_map(path, TerrainMap({"elevation": elevation}, 0.1))


# --- bad inputs ------------------------------------------------------------------------------

def test_truncated_hdf5(tmp_path, capsys):
    small_map(tmp_path / "m.h5")
    data = (tmp_path / "m.h5").read_bytes()
    (tmp_path / "t.h5").write_bytes(data[: len(data) // 2])
    assert_one_error_line(capsys, "map", "show", tmp_path / "t.h5", "--png", tmp_path / "o.png",
                          match="not a readable HDF5 file")
    assert not (tmp_path / "o.png").exists()


def test_foreign_hdf5(tmp_path, capsys):
    with h5py.File(tmp_path / "f.h5", "w") as handle:
        handle["images"] = np.zeros((2, 2))
    assert_one_error_line(capsys, "map", "show", tmp_path / "f.h5", "--png", tmp_path / "o.png", match="no /map group")
    assert_one_error_line(capsys, "map", "import", tmp_path / "f.h5", "--out", tmp_path / "m.h5", match="no /map group")


def test_layers_of_different_shapes(tmp_path, capsys):
    with h5py.File(tmp_path / "s.h5", "w") as handle:
        group = handle.create_group("map")
        group.attrs.update(resolution=0.1, origin_x=0.0, origin_y=0.0)
        group["elevation"] = np.zeros((3, 4), np.float32)
        group["a"] = np.zeros((4, 3), np.float32)
    assert_one_error_line(capsys, "map", "show", tmp_path / "s.h5", "--png", tmp_path / "o.png", match="shape")


def test_all_nan_maps(tmp_path, capsys):
    small_map(tmp_path / "nan.h5", np.full((3, 4), np.nan, np.float32))
    assert_one_error_line(capsys, "map", "show", tmp_path / "nan.h5", "--png", tmp_path / "o.png",
                          match="unknown (NaN)")
    message = {"info": {"resolution": 0.1, "length_x": 0.2, "length_y": 0.2, "pose": {"position": {"x": 0, "y": 0}}},
               "layers": ["elevation"], "basic_layers": [],
               "data": [{"layout": {"dim": [{"label": "column_index", "size": 2}, {"label": "row_index", "size": 2}]},
                         "data": [None] * 4}]}
    (tmp_path / "nan.json").write_text(json.dumps(message))
    line = assert_one_error_line(capsys, "map", "import", tmp_path / "nan.json", "--out", tmp_path / "m.h5",
                                 match="unknown (NaN) in every cell")
    assert "nan.json" in line


def test_pcd_without_points(tmp_path, capsys):
    (tmp_path / "e.pcd").write_text("VERSION 0.7\nFIELDS x y z\nSIZE 4 4 4\nTYPE F F F\nCOUNT 1 1 1\n"
                                    "WIDTH 0\nHEIGHT 1\nVIEWPOINT 0 0 0 1 0 0 0\nPOINTS 0\nDATA ascii\n")
    assert_one_error_line(capsys, "map", "import", tmp_path / "e.pcd", "--out", tmp_path / "m.h5", match="no points")
    assert not (tmp_path / "m.h5").exists()


def test_csv_with_missing_column(tmp_path, capsys):
    data = shared_data("chavez2018")
    (tmp_path / "d" / "heightmaps").mkdir(parents=True)
    (tmp_path / "d" / "heightmaps" / "bars1.png").symlink_to(data / "heightmaps" / "bars1.png")
    (tmp_path / "d" / "runs").mkdir()
    with open(tmp_path / "d" / "runs" / "bars1_training_1.csv", "w", newline="") as handle:
        writer = csv.writer(handle)
        writer.writerow(["", "TIMESTAMP", "S_RCP_X", "S_RCO_A", "S_RCO_B", "S_RCO_G"])
        writer.writerows([[k, k * 0.02, 0, 0, 0, 0] for k in range(100)])
    assert_one_error_line(capsys, "import-pioneer", tmp_path / "d", "--out", tmp_path / "out",
                          "--height-scale", "bars1=0.3", match="column S_RCP_Y is missing")


def test_unknown_suffix_and_missing_files(tmp_path, capsys):
    (tmp_path / "m.las").write_bytes(b"LASF")
    assert_one_error_line(capsys, "map", "import", tmp_path / "m.las", "--out", tmp_path / "m.h5",
                          match="unknown map format '.las'")
    assert_one_error_line(capsys, "map", "import", tmp_path / "nope.bag", "--out", tmp_path / "m.h5",
                          match="no such file")
    assert_one_error_line(capsys, "map", "show", tmp_path / "nope.h5", "--png", tmp_path / "o.png",
                          match="no such file")
    assert_one_error_line(capsys, "import-pioneer", tmp_path / "nowhere", "--out", tmp_path / "out",
                          match="runs/ and heightmaps/")


def test_truncated_bag(tmp_path, capsys):
    data = (shared_data("grid_map") / "grid_map.bag").read_bytes()
    (tmp_path / "t.bag").write_bytes(data[: len(data) // 2])
    assert_one_error_line(capsys, "map", "import", tmp_path / "t.bag", "--out", tmp_path / "m.h5",
                          match="not a readable ROS 1 bag")


def test_console_script_error_has_no_traceback(tmp_path):
    # the real entry point in a fresh interpreter, as a user would run it
    (tmp_path / "x.unknown").write_bytes(b"LASF")
    result = subprocess.run([sys.executable, "-m", "app.cli.main", "map", "import", str(tmp_path / "x.unknown"),
                             "--out", str(tmp_path / "m.h5")], capture_output=True, text=True, cwd=REPO,
                            env={**os.environ, "PYTHONPATH": str(REPO)}, timeout=loaded_limit(120))
    assert result.returncode == 1
    assert result.stderr.strip().splitlines() == [
        f"terrex: error: {tmp_path / 'x.unknown'}: unknown map format '.unknown' "
        f"(known: .bag .json .pcd .npy .png .h5 .hdf5)"]


# --- good paths ------------------------------------------------------------------------------

@pytest.mark.parametrize("name, options, shape", [
    ("grid_map.bag", [], (120, 40)),
    ("input_cloud.pcd", ["--resolution", "0.05"], None),
    pytest.param("terrain.png", ["--resolution", "0.02", "--height-scale", "0.3"], (500, 500),
                 marks=pytest.mark.slow),  # slow: a 500² map imported and drawn (0.5-0.8 s of CPU)
])
def test_import_then_show(tmp_path, capsys, name, options, shape):
    source = shared_data("grid_map") / name
    status, out, err = run_cli(capsys, "map", "import", source, "--out", tmp_path / "m.h5", *options)
    assert status == 0, err
    summary = json.loads(out)
    terrain = read_map(tmp_path / "m.h5")
    assert summary["shape"] == list(terrain.shape)
    if shape:
        assert terrain.shape == shape
    status, out, err = run_cli(capsys, "map", "show", tmp_path / "m.h5", "--png", tmp_path / "m.png")
    assert status == 0, err
    assert (tmp_path / "m.png").read_bytes()[:8] == PNG_SIGNATURE


def test_pioneer_run_file_round_trip(tmp_path, capsys):
    data = shared_data("chavez2018")
    status, out, err = run_cli(capsys, "import-pioneer", data, "--out", tmp_path / "runs", "--runs", "bumps2_training_4.csv")
    assert status == 0, err
    assert json.loads(out)["written"] == 1
    back = read_run(tmp_path / "runs" / "bumps2_training_4.h5")
    heightmap = read_heightmap(data / "heightmaps" / "bumps2.png", 0.8)   # heightmaps/height_scales.csv
    direct = pioneer_run(data / "runs" / "bumps2_training_4.csv", heightmap, resample_max(heightmap, 0.075))
    assert (back.robot, back.area, back.source) == (direct.robot, direct.area, direct.source)
    for name in ("t", "x", "y", "z", "roll", "pitch", "yaw", "v_cmd"):
        np.testing.assert_array_equal(getattr(back.trajectory, name), getattr(direct.trajectory, name))
    for method, values in direct.costs.items():
        np.testing.assert_array_equal(back.costs[method], values)
    np.testing.assert_array_equal(back.map.layer("elevation"), direct.map.layer("elevation"))
    # the run file is also a map source for the map commands
    status, _, err = run_cli(capsys, "map", "show", tmp_path / "runs" / "bumps2_training_4.h5", "--png", tmp_path / "r.png")
    assert status == 0, err
    status, out, err = run_cli(capsys, "map", "import", tmp_path / "runs" / "bumps2_training_4.h5",
                               "--out", tmp_path / "m.h5", "--resolution", "0.15")
    assert status == 0, err
    coarse = read_map(tmp_path / "m.h5")
    # world-aligned: the 0.075 m centres -4.9875 .. 4.9875 fall in 0.15 m cells -5.1 .. 5.1
    assert coarse.shape == (68, 68) and coarse.origin_x == pytest.approx(-5.1)


@pytest.mark.slow  # matplotlib's panels of every layer (about 1 s)
def test_show_draws_colour_panels(tmp_path, capsys):
    from PIL import Image

    elevation = np.arange(12, dtype=np.float32).reshape(3, 4)
    write_map(tmp_path / "c.h5", TerrainMap({"elevation": elevation, "a": -elevation, "b": elevation / 2}, 0.1))
    small_map(tmp_path / "e.h5")
    for name in ("c", "e"):
        status, _, err = run_cli(capsys, "map", "show", tmp_path / f"{name}.h5", "--png", tmp_path / f"{name}.png")
        assert status == 0, err
    with Image.open(tmp_path / "c.png") as colour, Image.open(tmp_path / "e.png") as plain:
        assert colour.width > 2.5 * plain.width  # elevation, a and b side by side
