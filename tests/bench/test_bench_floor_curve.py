"""bench/floor_curve.py's gaps: a model that predicts the constant is at gap 1, one that predicts
the truth at each pose's own yaw at gap 0, and the linear baseline is scored on the same poses."""

from __future__ import annotations

import copy

import numpy as np
import pytest
from tests.testkit.heading import random_heading_model, random_map

from bench import floor_curve
from costmodel.learn.fallback import shrink_network
from costmodel.sim.truth import pose_truth, scored_poses


class Fixed:
    """A model with ``score_cells`` returning given values on the scored poses of one run."""

    window = 16

    def __init__(self, values: np.ndarray) -> None:
        self.values = values

    def score_cells(self, terrain, rows, cols, yaw):
        assert np.shape(yaw) == np.shape(rows)
        return self.values


@pytest.mark.slow  # a 90 s run on a 20 m terrain, its pose truth and linear features: ~3-10 s
def test_the_constant_is_at_gap_1_and_the_truth_at_gap_0():
    terrain, run = floor_curve.terrain_run("spot", 0)
    truth = pose_truth(terrain, run, methods=["angle"], draws=floor_curve.POSE_TRUTH_DRAWS)
    keep = scored_poses(run, "angle", floor_curve.SCORED_WINDOW)
    baseline = floor_curve.linear_baseline([run], "angle")
    level = float(run.cost("angle")[keep].mean())

    constant = floor_curve.gaps(Fixed(np.full(keep.sum(), level)), baseline, level, [(run, truth)], "angle")
    assert constant["floor_gap"] == pytest.approx(1.0, abs=1e-6) and constant["n"] == keep.sum()
    exact = floor_curve.gaps(Fixed(truth["angle"][keep]), baseline, level, [(run, truth)], "angle")
    assert exact["floor_gap"] == pytest.approx(0.0, abs=1e-6)
    # fitted on these very poses, the linear fit is no worse than their mean
    assert exact["rmse"]["linear"] <= exact["rmse"]["constant"] and exact["linear_gap"] <= 1.0


@pytest.mark.slow  # a 90 s run on a 20 m terrain and its pose truth: ~3-10 s
def test_a_cached_run_and_truth_read_back_as_simulated(tmp_path):
    fresh, fresh_truth = floor_curve.cached_run("scarab2", 1, None, truth_of="slope")
    written, _ = floor_curve.cached_run("scarab2", 1, tmp_path, truth_of="slope")
    assert sorted(path.name for path in tmp_path.iterdir()) == ["scarab2-1-slope.npy", "scarab2-1.h5"]
    read, read_truth = floor_curve.cached_run("scarab2", 1, tmp_path, truth_of="slope")
    # the terrain's name (the training's validation split) and every pose's cell, yaw and cost survive
    assert read.source == fresh.source == written.source
    np.testing.assert_array_equal(np.stack(read.pose_cells()), np.stack(fresh.pose_cells()))
    np.testing.assert_array_equal(read.trajectory.yaw, fresh.trajectory.yaw)
    np.testing.assert_array_equal(read.cost("slope"), fresh.cost("slope"))
    np.testing.assert_array_equal(read_truth["slope"], fresh_truth["slope"])


def test_the_mean_of_several_models_scores_their_mean_on_the_widest_window():
    wide, narrow = Fixed(np.array([1.0, 4.0])), Fixed(np.array([3.0, 2.0]))
    narrow.window = 10
    mean = floor_curve.MeanOf([wide, narrow])
    assert mean.window == 16
    np.testing.assert_allclose(mean.score_cells(None, np.zeros(2), np.zeros(2), yaw=np.zeros(2)), [2.0, 3.0])


@pytest.mark.parametrize("alpha", [0.3, 1.0])
def test_a_model_without_its_fallback_scores_as_its_network_before_the_shrink(alpha):
    fitted = random_heading_model()
    shrunk = copy.deepcopy(fitted.network)
    shrink_network(shrunk, 1.7, alpha)
    card = copy.deepcopy(fitted.card)
    card["training"] = {"fallback": {"rule": "shrink", "alpha": alpha, "level": 1.7}}
    model = type(fitted)(shrunk, card)
    terrain = random_map((60, 60))
    rows, cols = np.meshgrid(np.arange(8, 50, 3), np.arange(40, 52, 3), indexing="ij")
    yaw = np.linspace(-3.0, 3.0, rows.size)
    args = (terrain, rows.ravel(), cols.ravel())
    restored = floor_curve.without_fallback(model).score_cells(*args, yaw=yaw)
    np.testing.assert_allclose(restored, fitted.score_cells(*args, yaw=yaw), rtol=1e-4, equal_nan=True)
    assert np.isfinite(restored).sum() > 20
    # the fall-back made it the constant: nothing to undo
    card["training"]["fallback"]["alpha"] = 0.0
    assert floor_curve.without_fallback(type(fitted)(shrunk, card)) is None
