"""The advance the Pioneer's traversability label thresholds, and what a stack learns from it
(costmodel.datasets.pioneer_labels.paper_advance, costmodel.learn.traversable_advance)."""

import numpy as np
import pytest

from costmodel.datasets.pioneer_labels import LABEL_ADVANCE_M, LABEL_ROWS, paper_advance, paper_labels
from costmodel.learn.logistic import Logistic
from costmodel.learn.metrics import auc
from costmodel.learn.traversable_advance import AdvanceStack, margin_weights, soft_labels
from tests.testkit.data import shared_data


def csv_columns(speed: np.ndarray, rate: float = 40.0, yaw: float = 0.7) -> dict[str, np.ndarray]:
    """CSV-like rows at ``rate`` Hz moving along ``yaw`` at ``speed`` m/s (per row), from t = 0."""
    t = np.arange(speed.size) / rate
    s = np.concatenate([[0.0], np.cumsum(speed[:-1]) / rate])
    zeros = np.zeros(speed.size)
    return {"t": t, "x": s * np.cos(yaw), "y": s * np.sin(yaw), "yaw": np.full(speed.size, yaw),
            "roll": zeros, "pitch": zeros}


def test_paper_advance_is_the_heading_displacement_the_label_thresholds():
    speed = np.r_[np.full(400, 0.15), np.zeros(300), np.full(400, 0.05)]
    columns = csv_columns(speed)
    advance, labels = paper_advance(columns), paper_labels(columns)
    np.testing.assert_array_equal(np.isnan(advance), np.isnan(labels))
    finite = np.isfinite(advance)
    np.testing.assert_array_equal(labels[finite], (advance[finite] > LABEL_ADVANCE_M).astype(float))
    # t in [2, 18] s only, and LABEL_ROWS rows ahead
    assert np.isnan(advance[columns["t"] < 2.0]).all() and np.isnan(advance[-LABEL_ROWS:]).all()
    row = 100   # 2.5 s, at a steady 0.15 m/s: the distance of LABEL_ROWS rows
    assert advance[row] == pytest.approx(0.15 * LABEL_ROWS / 40.0, rel=1e-9)
    assert advance[500] == pytest.approx(0.0, abs=1e-12)     # stopped
    # backwards along the heading is a negative advance
    back = paper_advance(csv_columns(np.full(400, -0.1)))
    assert np.nanmax(back) < 0


def test_pose_advance_matches_the_stored_label_of_an_imported_run(tmp_path):
    data = shared_data("chavez2018")
    from costmodel.core.traversability import TRAVERSABLE
    from costmodel.datasets.pioneer import import_pioneer, pose_advance
    from costmodel.io.h5files import read_run

    [path] = import_pioneer(data, tmp_path, pattern="custom1_training_1.csv", progress=False)
    run = read_run(path)
    label, advance = run.cost(TRAVERSABLE), pose_advance(run, data)
    np.testing.assert_array_equal(np.isnan(label), np.isnan(advance))
    finite = np.isfinite(label)
    np.testing.assert_array_equal(label[finite], (advance[finite] <= LABEL_ADVANCE_M).astype(float))
    assert finite.sum() > 100 and 0 < np.nanmedian(advance) < 0.3     # metres a 1.9 s look-ahead covers


def test_margin_weights_and_soft_labels_centre_on_the_threshold():
    advance = np.array([-0.05, 0.0, 0.08, 0.10, 0.11, 0.15, 0.3, np.nan])
    np.testing.assert_allclose(margin_weights(advance[:-1], 0.10, 0.05), [1.0, 1.0, 0.4, 0.0, 0.2, 1.0, 1.0])
    soft = soft_labels(advance, 0.10, 0.02)
    assert soft[3] == pytest.approx(0.5)
    assert np.all(np.diff(soft[:-1]) < 0) and soft[0] > 0.99 and soft[-2] < 1e-4 and np.isnan(soft[-1])
    with pytest.raises(ValueError):
        margin_weights(advance, 0.10, 0.0)
    with pytest.raises(ValueError):
        soft_labels(advance, 0.10, -1.0)


def test_weighted_logistic_ignores_the_zero_weight_poses_and_keeps_the_unweighted_fit():
    rng = np.random.default_rng(3)
    x = rng.normal(size=(400, 2))
    y = (x[:, 0] + 0.3 * rng.normal(size=400) > 0).astype(float)
    plain = Logistic(x, y)
    np.testing.assert_allclose(Logistic(x, y, np.ones(400)).coef, plain.coef, atol=1e-6)
    # flipped labels of weight 0 change nothing (the standardisation sees every pose, as before)
    flipped = y.copy()
    flipped[:100] = 1 - flipped[:100]
    weights = np.r_[np.zeros(100), np.ones(300)]
    np.testing.assert_allclose(Logistic(x, flipped, weights).coef, Logistic(x, y, weights).coef, atol=1e-6)
    assert not np.allclose(Logistic(x, flipped).coef, plain.coef, atol=1e-2)


def test_advance_stack_ranks_and_calibrates_from_the_advance():
    rng = np.random.default_rng(5)
    n = 3000
    z, features = rng.normal(size=n), rng.normal(size=(n, 2))
    advance = 0.12 - 0.05 * z + 0.03 * features[:, 0] + 0.03 * rng.normal(size=n)
    y = (advance <= 0.10).astype(float)
    stack = AdvanceStack(z, features, advance, y)
    # the regression recovers the advance's weights (clipping to [0, 0.225] m bends it little here)
    np.testing.assert_allclose(stack.advance(z, features)[:5], np.clip(advance, 0, 0.225)[:5], atol=0.12)
    p = stack.predict(z, features)
    assert np.all((p > 0) & (p < 1))
    assert auc(p, y) > 0.9
    assert abs(p.mean() - y.mean()) < 0.01       # the logistic link calibrates the level
    # a stack of the label alone, on the same inputs, ranks no better than the advance's
    assert auc(p, y) >= auc(Logistic(np.column_stack([z, features]), y).predict(np.column_stack([z, features])), y) - 0.01
