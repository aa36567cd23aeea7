"""The ridge penalty of a terrex-residual-v1 model's linear part (costmodel.learn.residual): the
moment-based fits equal the textbook ones, cross-validation equals refitting without each group,
and it chooses least squares where the features explain the cost and the constant where they
do not (few runs: a fit that would extrapolate)."""

from __future__ import annotations

import math

import numpy as np
import pytest
from tests.testkit.synthetic import synthetic_run

from costmodel.learn.residual import PENALTIES, Moments, choose_penalty, cv_groups, linear_fit


def data(seed: int, n: int = 300, signal: float = 1.0) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Nine features on different scales (one constant), a cost ``signal · (2 f0 − f3) + noise``
    and five groups of poses."""
    rng = np.random.default_rng(seed)
    features = rng.normal(size=(n, 9)) * np.array([0.1, 1.0, 5.0, 0.02, 1.0, 1.0, 1.0, 1.0, 1.0])
    features[:, 8] = 0.3
    costs = 3.0 + signal * (20 * features[:, 0] - 50 * features[:, 3]) + rng.normal(0, 1.0, n)
    return features, costs, np.arange(n) * 5 // n


def test_the_moment_fits_are_least_squares_ridge_and_the_mean():
    features, costs, _ = data(0)
    moments = Moments.of(features, costs)
    weights, intercept = moments.ridge(0.0)
    design = np.column_stack([features, np.ones(len(costs))])
    reference = np.linalg.lstsq(design, costs, rcond=None)[0]
    np.testing.assert_allclose(design @ np.r_[weights, intercept], design @ reference, atol=1e-8)
    # ridge on the standardized varying features, the constant one kept at weight 0
    varying = features[:, :8]
    mean, spread = varying.mean(axis=0), varying.std(axis=0)
    z = (varying - mean) / spread
    scaled = np.linalg.solve(z.T @ z + 2.0 * len(costs) * np.eye(8), z.T @ (costs - costs.mean()))
    weights, intercept = moments.ridge(2.0)
    np.testing.assert_allclose(weights[:8], scaled / spread, rtol=1e-8)
    assert weights[8] == pytest.approx(0.0, abs=1e-12)
    assert intercept == pytest.approx(costs.mean() - mean @ (scaled / spread))
    weights, intercept = moments.ridge(math.inf)
    assert not weights.any() and intercept == pytest.approx(costs.mean())
    assert moments.squared_error(weights, intercept) == pytest.approx(np.sum((costs - costs.mean()) ** 2))


def test_cross_validation_refits_without_each_group_and_chooses_by_the_data():
    features, costs, groups = data(1)
    penalty, scores = choose_penalty(features, costs, groups)
    assert list(scores) == [f"{p:g}" for p in PENALTIES]
    held = []
    for group in range(5):
        out = groups == group
        weights, intercept = Moments.of(features[~out], costs[~out]).ridge(0.3)
        held.append(features[out] @ weights + intercept - costs[out])
    assert scores["0.3"] == pytest.approx(np.sqrt(np.mean(np.concatenate(held) ** 2)), rel=1e-9)
    assert penalty <= 0.1                              # the features explain the cost: (nearly) least squares
    noise, noisy, few = data(2, n=40, signal=0.0)
    assert choose_penalty(noise, noisy, few)[0] >= 10  # they explain nothing: (nearly) the constant


def test_the_groups_are_terrains_runs_or_stretches_and_the_card_says_the_choice():
    one, other = synthetic_run(5, poses=80), synthetic_run(6, poses=80)
    np.testing.assert_array_equal(cv_groups([one, other], [3, 2]), [0, 0, 0, 1, 1])   # two maps: two terrains
    np.testing.assert_array_equal(cv_groups([one], [10]), np.repeat(np.arange(5), 2))  # one run: five stretches
    head, record = linear_fit([one, other], "velocity", (0.6, 0.4))
    assert record["penalty"] in {f"{p:g}" for p in PENALTIES} and set(record["cv_rmse"]) == set(map("{:g}".format, PENALTIES))
    assert "2 groups" in record["chosen_by"] and head.level > 0
