"""Ground truth from the simulator: known values on hand-made terrain, agreement with simulated
runs, the run file's /truth, and training that never reads it."""

from __future__ import annotations

import math

import numpy as np
import pytest

from app.cli.main import main
from costmodel.core.costs import C_MAX, adjust
from costmodel.core.errors import TerrexError
from costmodel.io.h5files import read_run, read_truth, write_run
from costmodel.sim import generate_terrain, simulate_run
from costmodel.sim.truth import floor_rmse, pose_truth, pose_values, stuck_mask, truth_fields
from tests.testkit.simulated import uniform_terrain


def plane(size: int, slope_deg: float, along: str = "x") -> np.ndarray:
    """Ground rising at ``slope_deg`` along x (columns) or y (rows), ``size`` cells a side."""
    rise = np.tan(np.radians(slope_deg)) * 0.075 * np.arange(size)
    return np.tile(rise, (size, 1)) if along == "x" else np.tile(rise[:, None], (1, size))


def test_a_stuck_robot_s_velocity_truth_is_near_c_max():
    # grass of 40 cm: scarab2's belly ploughs it, no headway in any heading (its position noise
    # still makes a few millimetres of apparent motion, so the cost is not exactly 10·tanh(5))
    terrain = uniform_terrain(np.zeros((40, 40)), vegetation=0.4)
    truth = truth_fields(terrain, "scarab2", methods=["velocity"], headings=4, draws=4)["velocity"]
    assert np.all((truth.mean > 9.0) & (truth.mean <= np.float32(adjust(50.0))))
    assert stuck_mask(terrain, "scarab2", 4).all() and not stuck_mask(terrain, "spot", 4).any()


@pytest.mark.slow  # the truth of a tilted plane in every heading (about 3 s)
def test_slope_truth_on_an_inclined_plane_is_its_tilt_in_every_heading():
    terrain = uniform_terrain(plane(48, 12.0))
    truth = truth_fields(terrain, "scarab2", methods=["slope"], headings=8, draws=8)["slope"]
    inner = truth.mean[:, 12:-12, 12:-12]          # feet and lag stay on the plane
    # 1 + 12° (Eq. 7, then Eq. 9); the 0.3° attitude noise adds a few hundredths
    assert inner.mean() == pytest.approx(adjust(13.0), abs=0.03)
    assert np.all(np.abs(inner - adjust(13.0)) < 0.05 + 6 * truth.stderr[:, 12:-12, 12:-12])


@pytest.mark.slow  # simulated drives up and down a slope (about 1 s)
def test_velocity_truth_depends_on_the_heading_uphill_or_down():
    terrain = uniform_terrain(plane(64, 15.0))     # rising along +x
    truth = truth_fields(terrain, "spot", methods=None, headings=4, draws=4)
    assert set(truth) == {"angle"}                 # spot's run files carry the angle cost only
    velocity = truth_fields(terrain, "scarab2", methods=["velocity"], headings=4, draws=16)["velocity"].mean
    uphill, downhill = velocity[0, 20:-20, 20:-20].mean(), velocity[2, 20:-20, 20:-20].mean()
    # traction 1 - (tan 15° / 0.7)² = 0.853 both ways, climbing 1 / (1 + sin 15° / COT) = 0.885
    # for scarab2 (COT 2) uphill only: c_v ~ 1 / 0.755 = 1.32 uphill, 1 / 0.853 = 1.17 downhill
    assert uphill == pytest.approx(adjust(1 / (0.885 * 0.853)), rel=0.04)
    assert downhill == pytest.approx(adjust(1 / 0.853), rel=0.04)


@pytest.mark.slow  # the truth of a whole 6 m terrain in 8 headings, against two runs
def test_truth_is_the_field_the_measured_costs_sample():
    terrain = generate_terrain(9, size_m=6)
    runs = [simulate_run(terrain, "scarab2", seed) for seed in (1, 2)]
    truth = truth_fields(terrain, "scarab2", methods=["velocity", "slope"], headings=8, draws=4)
    for method in ("velocity", "slope"):
        predicted = np.concatenate([pose_values(truth[method].mean, run) for run in runs])
        measured = np.concatenate([run.cost(method) for run in runs])
        ok = np.isfinite(measured)
        assert abs(np.mean(predicted[ok] - measured[ok])) < 0.15          # unbiased
        assert np.corrcoef(predicted[ok], measured[ok])[0, 1] > 0.8
        floor = floor_rmse(runs, [truth[method].mean] * 2, method, window=8)
        assert floor["rmse"] < 0.6 * measured[ok].std() and floor["n"] > 1000


@pytest.mark.slow  # a run's poses against the truth field (about 1 s)
def test_the_truth_at_a_run_s_poses_is_the_field_at_their_cell_and_yaw():
    """pose_truth at poses put on cell centres heading along bins equals the field there (within
    the Monte-Carlo error), beats the binned field against the measured costs of a run, and
    refuses a method the robot does not have."""
    terrain = generate_terrain(9, size_m=6)
    run = simulate_run(terrain, "spot", 3)
    field = truth_fields(terrain, "spot", headings=8, draws=16)["angle"]
    rows, cols = run.pose_cells()
    k = np.arange(rows.size) % 8
    trajectory = run.trajectory
    trajectory.yaw = 2 * np.pi * k / 8                   # the poses turned onto the bins' headings
    trajectory.x, trajectory.y = (cols + 0.5) * 0.075, (rows + 0.5) * 0.075
    at_bins = pose_truth(terrain, run, draws=16)["angle"]
    difference = at_bins - field.mean[k, rows, cols]
    assert np.all(np.abs(difference) < 6 * np.hypot(field.stderr[k, rows, cols], field.stderr[k, rows, cols]) + 1e-3)
    measured = simulate_run(terrain, "spot", 3)
    own = pose_truth(terrain, measured, draws=16)["angle"] - measured.cost("angle")
    binned = pose_values(field.mean, measured) - measured.cost("angle")
    assert np.sqrt(np.mean(own ** 2)) <= np.sqrt(np.mean(binned ** 2)) + 0.002
    with pytest.raises(TerrexError, match="no 'velocity' cost"):
        pose_truth(terrain, measured, methods=["velocity"])


def test_truth_is_deterministic_and_checks_its_arguments():
    terrain = uniform_terrain(plane(24, 5.0, along="y"))
    first = truth_fields(terrain, "spot", headings=2, draws=3)["angle"]
    assert np.array_equal(first.mean, truth_fields(terrain, "spot", headings=2, draws=3)["angle"].mean)
    assert first.mean.shape == (2, 24, 24) and first.mean.dtype == np.float32
    with pytest.raises(TerrexError, match="scarab2 has no 'angle' cost"):
        truth_fields(terrain, "scarab2", methods=["angle"])
    with pytest.raises(TerrexError, match="draws must be an integer >= 2"):
        truth_fields(terrain, "spot", draws=1)
    with pytest.raises(TerrexError, match="not simulated"):
        truth_fields(terrain, "pioneer3at")


def test_simulate_truth_writes_truth_that_training_never_reads(tmp_path, capsys):
    import costmodel

    assert main(["simulate", "--robot", "spot", "--runs", "1", "--seed", "4", "--size-m", "6", "--out",
                 str(tmp_path), "--truth", "--truth-headings", "4", "--truth-draws", "2"]) == 0
    assert "with their truth" in capsys.readouterr().out
    path = tmp_path / "spot_seed4_000.h5"
    truth = read_truth(path)
    assert set(truth) == {"angle"} and truth["angle"].values.shape == (4, 80, 80)
    assert truth["angle"].attrs["headings"] == 4 and truth["angle"].attrs["draws"] == 2
    run = read_run(path)
    bare = write_run(tmp_path / "bare.h5", run)
    assert read_truth(bare) == {}
    # the same run with or without /truth trains bit for bit the same model
    models = [costmodel.train([read_run(p)], robot="spot", cost="angle", epochs=2, val_fraction=0.0)
              for p in (path, bare)]
    for a, b in zip(models[0].network.state_dict().values(), models[1].network.state_dict().values()):
        assert np.array_equal(a.numpy(), b.numpy())
    assert models[0].card["datasets"][0]["sha256"] == models[1].card["datasets"][0]["sha256"]


def test_truth_of_the_wrong_shape_is_refused(tmp_path):
    from costmodel.core.errors import FormatError
    from costmodel.io.h5files import TruthLayer

    run = simulate_run(generate_terrain(1, size_m=6), "spot", 1)
    with pytest.raises(FormatError, match=r"truth 'angle' has shape \(4, 10, 10\)"):
        write_run(tmp_path / "bad.h5", run, truth={"angle": TruthLayer(np.ones((4, 10, 10)))})
    with pytest.raises(FormatError, match="unknown cost method 'speed'"):
        write_run(tmp_path / "bad.h5", run, truth={"speed": TruthLayer(np.ones(run.map.shape))})
    import h5py

    good = write_run(tmp_path / "good.h5", run, truth={"angle": TruthLayer(np.ones(run.map.shape))})
    with h5py.File(good, "a") as handle:
        handle["truth"].create_dataset("slope", data=np.ones((3, 3)))
    with pytest.raises(FormatError, match=r"/truth/slope must be a float \[H, W\] or \[K, H, W\]"):
        read_truth(good)


@pytest.mark.slow  # truths of several terrains and robots (about 1 s)
def test_c_max_bounds_every_truth():
    terrain = generate_terrain(3, size_m=6)
    for field in truth_fields(terrain, "scarab2", headings=2, draws=2).values():
        assert np.all((field.mean >= 0.99) & (field.mean < C_MAX)) and not math.isnan(field.stderr.max())
