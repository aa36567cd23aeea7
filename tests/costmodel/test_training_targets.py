"""The recipe's ``target_clip``: the fit's training targets above a quantile of themselves set
to it (``costmodel.learn.targets``), while the validation, the fall-back and the card keep the
measured costs; off by default."""

from __future__ import annotations

import math

import numpy as np
import pytest

import costmodel
from costmodel.core.errors import TerrexError
from costmodel.learn import training as training_module
from costmodel.learn.recipe import DEFAULT_RECIPE
from costmodel.learn.targets import clip_targets
from costmodel.model.network import ARCHITECTURE_ID
from costmodel.model.samples import extract_samples
from tests.testkit.synthetic import synthetic_run

CHANNELS = ["elevation", "a", "b"]


@pytest.fixture(scope="module")
def samples():
    return extract_samples([synthetic_run(seed, poses=200) for seed in (0, 1)], channels=CHANNELS, window=8,
                           cost="velocity")


def test_costs_above_the_quantile_become_it_and_the_rest_are_kept(samples):
    clipped, ceiling = clip_targets(samples, 0.9)
    assert ceiling == pytest.approx(float(np.quantile(samples.costs, 0.9)))
    above = samples.costs > ceiling
    assert 0 < above.sum() <= math.ceil(0.1 * len(samples))
    assert np.all(clipped.costs[above] == np.float32(ceiling))
    assert np.array_equal(clipped.costs[~above], samples.costs[~above])
    assert clipped.costs.dtype == samples.costs.dtype
    assert clipped.features is samples.features and np.array_equal(clipped.yaw, samples.yaw)
    assert samples.costs.max() > ceiling          # the samples given are not changed


def test_no_quantile_keeps_the_samples_and_is_the_default(samples):
    assert DEFAULT_RECIPE.target_clip is None
    assert clip_targets(samples, None) == (samples, None)


@pytest.mark.parametrize("bad", [0, 1, 1.5, -0.1, math.nan, True, "0.99"])
def test_a_quantile_outside_zero_to_one_is_a_clear_error(samples, bad):
    with pytest.raises(TerrexError, match="target clip"):
        clip_targets(samples, bad)


@pytest.mark.parametrize("quantile", [None, 0.8])
def test_a_training_fits_the_clipped_targets_and_records_the_ceiling(monkeypatch, quantile):
    runs = [synthetic_run(seed, size=40, poses=200) for seed in range(5)]
    fitted: list[np.ndarray] = []
    real_fit = training_module.fit

    def recording_fit(network, train_samples, *args, **kwargs):
        fitted.append(train_samples.costs.copy())
        return real_fit(network, train_samples, *args, **kwargs)

    monkeypatch.setattr(training_module, "fit", recording_fit)
    model = costmodel.train(runs, robot="scarab2", cost="velocity", epochs=1, seed=0, architecture_id=ARCHITECTURE_ID,
                            fallback="shrink", target_clip=quantile)
    training = model.card["training"]
    measured_mean = training["fallback"]["level"]      # the fall-back's level: the measured costs' mean
    if quantile is None:
        assert training["target_clip"] is None
        assert float(fitted[0].mean()) == pytest.approx(measured_mean, rel=1e-6)
        return
    ceiling = training["target_clip"]["ceiling"]
    assert training["target_clip"]["quantile"] == quantile
    assert float(fitted[0].max()) == pytest.approx(ceiling, rel=1e-6)
    assert float(np.mean(fitted[0] < ceiling)) == pytest.approx(quantile, abs=0.05)
    assert float(fitted[0].mean()) < measured_mean
