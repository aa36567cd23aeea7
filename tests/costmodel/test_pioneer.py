"""The Chavez 2018 Pioneer 3AT runs as run files, and the check of their heightmap mapping."""

import csv
import json

import numpy as np
import pytest

from tests.testkit.data import shared_data
from costmodel import POSE_RATE_HZ, read_run
from costmodel.core.costs import adjust
from costmodel.core.errors import FormatError
from app.cli.main import main
from costmodel.io.importers.heightmap import read_heightmap_image
from costmodel.datasets.pioneer import (INFERRED_HEIGHT_SCALES_M, MAPPINGS, V_CMD, height_scales, import_pioneer,
                                        read_heightmap, read_run_csv)
from costmodel.datasets.pioneer_tilt import fit_height_scale, footprint_slopes, tilt_correlations
from costmodel.core.terrain_map import TerrainMap

# 4 runs on each of the 11 heightmaps: enough poses (~38,000) for a stable correlation, fast
# (with the heightmaps' own heights, 2 runs each gave a pitch correlation of only 0.54: the bar
# maps' measured tilt is large against their 0.3 m heights, and a few runs decide the pool)
SUBSET = "*_training_[1-4].csv"


def test_import_a_few_runs(tmp_path):
    data = shared_data("chavez2018")
    skipped = []
    paths = import_pioneer(data, tmp_path, pattern="custom1_training_[12].csv", progress=False, skipped=skipped)
    assert [p.name for p in paths] == ["custom1_training_1.h5", "custom1_training_2.h5"] and not skipped
    run = read_run(paths[0])
    assert (run.robot, run.area, run.source) == ("pioneer3at", "custom1", "chavez2018/custom1_training_1.csv")
    terrain = run.map
    assert terrain.resolution == 0.075 and terrain.shape == (134, 134)
    assert (terrain.origin_x, terrain.origin_y) == pytest.approx((-5.025, -5.025))
    traj = run.trajectory
    assert traj.feet is None
    np.testing.assert_allclose(np.diff(traj.t), 1 / POSE_RATE_HZ, atol=1e-9)
    assert np.all(traj.v_cmd == V_CMD)
    # the poses are the CSV's S_ columns, resampled
    columns = read_run_csv(data / "runs" / "custom1_training_1.csv")
    t, first = np.unique(columns["t"], return_index=True)
    np.testing.assert_allclose(traj.x, np.interp(traj.t + t[0], t, columns["x"][first]))
    yaw = np.interp(traj.t + t[0], t, np.unwrap(columns["yaw"][first]))
    np.testing.assert_allclose(np.angle(np.exp(1j * (traj.yaw - yaw))), 0.0, atol=1e-9)
    assert traj.t[-1] == pytest.approx(np.floor((t[-1] - t[0]) * 10) / 10)
    assert set(run.costs) == {"velocity", "slope", "difference", "traversable"}
    easiest = adjust(np.array(1.0))  # Eq. 9 of a raw cost of 1
    for method in ("velocity", "slope", "difference"):
        assert np.all((run.costs[method] >= easiest - 1e-12) & (run.costs[method] < 10.0))
    # the map keeps the maximal elevation: resampling never raises or lowers the top
    full = read_heightmap(data / "heightmaps" / "custom1.png", 1.0)   # custom1: 1 m (height_scales.csv)
    assert np.nanmax(terrain.layer("elevation")) == np.nanmax(full.layer("elevation"))
    rows, cols = run.pose_cells()
    assert terrain.contains_cell(rows, cols).all()


def test_short_runs_skipped(tmp_path):
    data = shared_data("chavez2018")
    skipped = []
    paths = import_pioneer(data, tmp_path, pattern="steps1_training_1.csv", progress=False, skipped=skipped)
    assert paths == [] and skipped == ["steps1_training_1.csv"]


def fake_dataset(tmp_path, header, rows, scales="heightmap,height_of_white_m,source\nbars1,0.3,test\n"):
    data = shared_data("chavez2018")
    (tmp_path / "heightmaps").mkdir(parents=True)
    (tmp_path / "heightmaps" / "bars1.png").symlink_to(data / "heightmaps" / "bars1.png")
    (tmp_path / "heightmaps" / "height_scales.csv").write_text(scales)
    (tmp_path / "runs").mkdir()
    with open(tmp_path / "runs" / "bars1_training_1.csv", "w", newline="") as handle:
        writer = csv.writer(handle)
        writer.writerow(header)
        writer.writerows(rows)
    return tmp_path


def test_missing_column_named(tmp_path):
    header = ["", "TIMESTAMP", "S_RCP_X", "S_RCP_Y", "S_RCO_A", "S_RCO_G"]
    data = fake_dataset(tmp_path / "d", header, [[k, k * 0.1, 0, 0, 0, 0] for k in range(30)])
    with pytest.raises(FormatError, match="column S_RCO_B is missing"):
        import_pioneer(data, tmp_path / "out", progress=False)


def test_footprint_slopes_of_a_plane():
    rows, cols = np.indices((60, 60))
    terrain = TerrainMap({"elevation": 0.1 * (cols + 0.5) * 0.05 + 0.2 * (rows + 0.5) * 0.05}, 0.05)
    x = np.array([1.5, 1.5])
    y = np.array([1.5, 1.5])
    forward, left = footprint_slopes(terrain, x, y, np.array([0.0, np.pi / 2]))
    np.testing.assert_allclose(forward, [0.1, 0.2], atol=1e-6)  # float32 elevations
    np.testing.assert_allclose(left, [0.2, -0.1], atol=1e-6)


@pytest.mark.slow  # every shared Pioneer run read and its tilt measured (about 2 s)
def test_readme_mapping_supported_by_measured_tilt():
    correlations = tilt_correlations(shared_data("chavez2018"), pattern=SUBSET)
    readme = correlations["readme"]
    assert readme["n"] > 10_000
    # measured pitch and roll follow the heightmap's slope under the robot, with ROS signs
    assert readme["pitch"] > 0.6 and readme["roll"] > 0.6
    # and no other orientation of the heightmap comes close, nor swapped roll/pitch columns
    # (on all 160 runs the best alternative reaches 0.11; a 44-run subset allows chance)
    bar = min(readme["pitch"], readme["roll"]) - 0.2
    for name in MAPPINGS:
        if name != "readme":
            assert max(abs(correlations[name]["pitch"]), abs(correlations[name]["roll"])) < bar, name
    assert max(abs(readme["pitch_vs_roll_column"]), abs(readme["roll_vs_pitch_column"])) < bar


def test_each_heightmap_gets_its_own_height(tmp_path, capsys):
    data = shared_data("chavez2018")
    grey = read_heightmap_image(data / "heightmaps" / "bars1.png").max()
    heights = {}
    [path] = import_pioneer(data, tmp_path / "a", pattern="bars1_training_2.csv", progress=False, heights_used=heights)
    assert heights == {"bars1": {"z": 0.3, "from": "height_scales.csv"}}
    assert np.nanmax(read_run(path).map.layer("elevation")) == pytest.approx(0.3 * grey, rel=1e-6)
    # the CLI's --height-scale overrides the file, and the summary says which height was used
    out = tmp_path / "b"
    assert main(["import-pioneer", str(data), "--out", str(out), "--runs", "bars1_training_2.csv",
                 "--height-scale", "bars1=0.6"]) == 0
    summary = json.loads(capsys.readouterr().out)
    assert summary["heights"] == {"bars1": {"z": 0.6, "from": "override"}}
    assert np.nanmax(read_run(out / "bars1_training_2.h5").map.layer("elevation")) == pytest.approx(0.6 * grey, rel=1e-6)
    # every heightmap of the shared data has a height; bars3's is the documented decision
    scales = height_scales(data)
    assert scales["bars3"] == {"z": INFERRED_HEIGHT_SCALES_M["bars3"], "from": "inferred"}
    assert {"bumps1": 0.5, "bumps2": 0.8, "custom1": 1.0}.items() <= {k: v["z"] for k, v in scales.items()}.items()


def test_a_heightmap_without_height_is_an_error_naming_it(tmp_path, capsys):
    header = ["", "TIMESTAMP", "S_RCP_X", "S_RCP_Y", "S_RCO_A", "S_RCO_B", "S_RCO_G"]
    data = fake_dataset(tmp_path / "d", header, [[k, k * 0.1, 0, 0, 0, 0, 0] for k in range(30)],
                        scales="heightmap,height_of_white_m,source\nbars1,,no world file\n")
    with pytest.raises(FormatError, match=r"heightmap 'bars1' has no height.*--height-scale bars1=Z"):
        import_pioneer(data, tmp_path / "out", progress=False)
    assert main(["import-pioneer", str(data), "--out", str(tmp_path / "o"), "--height-scale", "bars1=0.3"]) == 0
    capsys.readouterr()
    for bad in ("bars1", "bars1=x", "=0.3", "bars1=-1"):
        assert main(["import-pioneer", str(data), "--out", str(tmp_path / "o"), "--height-scale", bad]) == 1
        err = capsys.readouterr().err
        assert err.startswith("terrex: error: ") and err.count("\n") == 1, err


@pytest.mark.slow  # the tilt fit over 30 real runs (about 0.4 s of CPU)
def test_bars3_height_decided_from_the_tilt_relative_to_bars1():
    """The tilt fit is biased on bar maps (bars1, known 0.3 m, fits far higher), by a factor
    of the kind of map; bars3 against bars1 gives the decided height (docs/pioneer.md)."""
    data = shared_data("chavez2018")
    bars1, bars3 = fit_height_scale(data, "bars1"), fit_height_scale(data, "bars3")   # all 15 runs each
    ratio = bars3["gain"] / bars1["gain"]
    assert 0.75 < ratio < 1.25
    assert abs(0.3 * ratio - INFERRED_HEIGHT_SCALES_M["bars3"]) < 0.075
