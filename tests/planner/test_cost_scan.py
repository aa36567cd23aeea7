"""The costs check's one compiled pass (planner.cost_scan) against numpy's NaN-skipping minimum,
and the entries it must hand back to be read again (sign bit set, +0.0)."""

from __future__ import annotations

import numpy as np
import pytest

from planner.cost_scan import SIGNED, lowest_and_sample, sampled
from planner.errors import PlanningError
from planner.grid import SAMPLE_RUN, SAMPLE_RUNS, prepare


@pytest.mark.parametrize("dtype", [np.float32, np.float64])
def test_lowest_equals_numpy_fmin_and_the_sample_is_the_one_taken_alone(dtype):
    rng = np.random.default_rng(3)
    flat = rng.uniform(0.5, 9.0, size=10_007).astype(dtype)
    flat[rng.integers(0, flat.size, 50)] = np.nan
    flat[rng.integers(0, flat.size, 50)] = np.inf
    lowest, sample = lowest_and_sample(flat, np.inf, 8.0, SAMPLE_RUNS, SAMPLE_RUN)
    assert lowest == float(np.fmin.reduce(flat))
    np.testing.assert_array_equal(sample, sampled(flat, np.inf, 8.0, SAMPLE_RUNS, SAMPLE_RUN))
    assert sample.size and sample.max() < 8.0  # the lethal rule applied to the sample


@pytest.mark.parametrize("dtype", [np.float32, np.float64])
def test_every_nan_reads_nan_and_a_sign_bit_or_zero_is_handed_back(dtype):
    assert np.isnan(lowest_and_sample(np.full(9, np.nan, dtype), np.inf, np.inf, 4, 2)[0])
    assert lowest_and_sample(np.array([np.inf, np.inf], dtype), np.inf, np.inf, 4, 2)[0] == np.inf
    for bad in (0.0, -0.0, -2.0, -np.nan):
        flat = np.array([3.0, 2.0, bad, 4.0], dtype)
        assert lowest_and_sample(flat, np.inf, np.inf, 4, 2)[0] == SIGNED


def test_prepare_reads_again_what_the_pass_hands_back():
    negative_nan = np.array([[3.0, -np.nan], [2.0, 5.0]], np.float32)  # unknown, not a bad cost
    assert prepare(negative_nan).min_cost == 2.0
    assert prepare(negative_nan, unknown_cost=1.5).min_cost == 1.5
    for bad in (0.0, -0.0):
        with pytest.raises(PlanningError, match="cost <= 0"):
            prepare(np.array([[1.0, bad]]))
