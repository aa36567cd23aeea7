"""The fused stack kernel (costmodel.model.stack_dense, stack_kernels): its logits equal the
unfused arithmetic — the features' linear part of heading_features.dense_linear plus the weighted,
clipped Fourier score — at every bin, with each group of features weighed or skipped, NaN where
the coefficient map is, and the least over the bins; and a stacked heading-aware model weighing
all nine features gives the pose's P in every costmap bin; a heading-free stack's linear part is
the roughness field's."""

from __future__ import annotations

import numpy as np
import pytest
from tests.testkit.heading import random_map
from tests.testkit.stacked import random_classifier, stack_head

from costmodel.model.fourier import heading_basis
from costmodel.model.heading_features import FEATURES, dense_linear
from costmodel.model.oriented import bin_heading
from costmodel.model.stack_dense import roughness_linear, stack_fields, stack_logits
from costmodel.model.stacked import stacked

EVERY_FEATURE = dict(zip(FEATURES, (0.8, -0.5, 12.0, 6.0, -4.0, 1.5, 3.0, -2.5, 2.0)))
Z_RANGE = (-4.0, 1.5)


def unfused(fields, head, coefficients: np.ndarray, basis: np.ndarray, headings: np.ndarray) -> np.ndarray:
    """The logits the kernel fuses, computed in separate steps (float64 where it can)."""
    linear = dense_linear(fields, headings, np.asarray(head.linear.weights), head.linear.intercept)
    z = np.clip(np.tensordot(basis.astype(np.float64), coefficients.astype(np.float64), axes=1), *Z_RANGE)
    return head.score_weight * z + linear


@pytest.mark.parametrize("weights", [EVERY_FEATURE,
                                     {"roughness": 9.0, "step_up": 3.0, "step_down": -2.0},   # no mid, no corners
                                     {"slope_ahead": 2.0, "roughness_ahead": 5.0},            # mid only
                                     {"diagonal_rise": 4.0, "twist": -3.0}])                  # corners only
def test_the_fused_logits_are_the_unfused_arithmetic(weights):
    terrain = random_map((37, 45))
    head = stack_head(weights)
    rng = np.random.default_rng(3)
    coefficients = rng.normal(0.0, 2.0, (5, *terrain.shape)).astype(np.float32)
    coefficients[:, 5:9, 10:30] = np.nan                   # cells the network does not score
    headings = np.array([bin_heading(k, 12) for k in range(12)])
    basis = heading_basis(headings, 2).astype(np.float32)
    fields = stack_fields(head.linear, terrain)
    every = stack_logits(fields, head.linear, head.score_weight, coefficients, basis, headings, Z_RANGE, least=False)
    expected = unfused(fields, head, coefficients, basis, headings)
    assert every.shape == (12, *terrain.shape) and every.dtype == np.float32
    assert np.array_equal(np.isnan(every), np.isnan(expected)) and np.isnan(every[:, 6, 20]).all()
    np.testing.assert_allclose(every, expected, rtol=1e-5, atol=1e-4)
    assert (np.abs(np.diff(every, axis=0)) > 1e-3).any()   # the bins differ: headings matter
    least = stack_logits(fields, head.linear, head.score_weight, coefficients, basis, headings, Z_RANGE, least=True)
    np.testing.assert_array_equal(least[0], np.min(every, axis=0))   # NaN where every bin is


def test_a_stacked_heading_aware_model_weighing_every_feature_is_the_pose_probability():
    model = stacked(random_classifier("fourier"), stack_head(EVERY_FEATURE), {})
    terrain = random_map((41, 47))
    every = model.costmap(terrain, heading="all")
    rng = np.random.default_rng(1)
    rows, cols = rng.integers(0, terrain.shape[0], 300), rng.integers(0, terrain.shape[1], 300)
    k = np.arange(rows.size) % model.headings
    pose = model.score_cells(terrain, rows, cols, np.array([bin_heading(int(b), model.headings) for b in k]))
    dense = every[k, rows, cols]
    scored = np.isfinite(pose)
    assert scored.sum() > 100 and np.array_equal(scored, np.isfinite(dense))
    np.testing.assert_allclose(dense[scored], pose[scored], rtol=1e-4, atol=1e-6)
    np.testing.assert_array_equal(model.costmap(terrain), np.min(every, axis=0))


def test_a_heading_free_linear_part_is_the_features_at_any_heading():
    terrain = random_map((33, 39))
    head = stack_head({"roughness": 17.0}, intercept=0.3)
    fields = stack_fields(head.linear, terrain)
    found = roughness_linear(fields, head.linear)
    assert found.shape == (1, *terrain.shape) and found.dtype == np.float32
    for heading in (0.0, 2.1):
        expected = dense_linear(fields, np.array([heading]), np.asarray(head.linear.weights), head.linear.intercept)
        np.testing.assert_allclose(found, expected, rtol=1e-6, atol=1e-6)
    assert np.ptp(found) > 0.1        # the roughness varies over the map
