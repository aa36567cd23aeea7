"""The Chavez 2018 Pioneer 3AT runs as run files, and the check of their heightmap mapping."""

import csv

import numpy as np
import pytest

from conftest import shared_data
from costmodel import POSE_RATE_HZ, read_run
from costmodel.costs import adjust
from costmodel.errors import FormatError
from costmodel.pioneer import (MAPPINGS, V_CMD, footprint_slopes, import_pioneer, read_heightmap, read_run_csv,
                               tilt_correlations)
from costmodel.terrain_map import TerrainMap

# 2 runs on each of the 11 heightmaps: enough poses (~18,000) for a stable correlation, fast
SUBSET = "*_training_[12].csv"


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
    assert set(run.costs) == {"velocity", "slope", "difference"}
    easiest = adjust(np.array(1.0))  # Eq. 9 of a raw cost of 1
    for values in run.costs.values():
        assert np.all((values >= easiest - 1e-12) & (values < 10.0))
    # the map keeps the maximal elevation: resampling never raises or lowers the top
    full = read_heightmap(data / "heightmaps" / "custom1.png")
    assert np.nanmax(terrain.layer("elevation")) == np.nanmax(full.layer("elevation"))
    rows, cols = run.pose_cells()
    assert terrain.contains_cell(rows, cols).all()


def test_short_runs_skipped(tmp_path):
    data = shared_data("chavez2018")
    skipped = []
    paths = import_pioneer(data, tmp_path, pattern="steps1_training_1.csv", progress=False, skipped=skipped)
    assert paths == [] and skipped == ["steps1_training_1.csv"]


def fake_dataset(tmp_path, header, rows):
    data = shared_data("chavez2018")
    (tmp_path / "heightmaps").mkdir(parents=True)
    (tmp_path / "heightmaps" / "bars1.png").symlink_to(data / "heightmaps" / "bars1.png")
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


def test_readme_mapping_supported_by_measured_tilt():
    correlations = tilt_correlations(shared_data("chavez2018"), pattern=SUBSET)
    readme = correlations["readme"]
    assert readme["n"] > 10_000
    # measured pitch and roll follow the heightmap's slope under the robot, with ROS signs
    assert readme["pitch"] > 0.6 and readme["roll"] > 0.6
    # and no other orientation of the heightmap comes close, nor swapped roll/pitch columns
    # (on all 160 runs the best alternative reaches 0.12; a 22-run subset allows chance)
    bar = min(readme["pitch"], readme["roll"]) - 0.2
    for name in MAPPINGS:
        if name != "readme":
            assert max(abs(correlations[name]["pitch"]), abs(correlations[name]["roll"])) < bar, name
    assert max(abs(readme["pitch_vs_roll_column"]), abs(readme["roll_vs_pitch_column"])) < bar
