"""The training loop's averaged weights (``average_epochs``): what it keeps, checked against
trainings of the plain loop."""

from __future__ import annotations

import pytest
import torch

from costmodel.core.errors import TerrexError
from costmodel.learn.fit import fit
from costmodel.model.features import feature_channels
from costmodel.model.network import CostNet
from costmodel.model.samples import extract_samples
from tests.testkit.synthetic import synthetic_run

CHANNELS = ["elevation", "a", "b"]


@pytest.fixture(scope="module")
def samples():
    return extract_samples([synthetic_run(0, poses=200), synthetic_run(1, poses=200)], channels=CHANNELS, window=8,
                           cost="velocity")


def trained(samples, epochs: int, **options) -> dict[str, torch.Tensor]:
    torch.manual_seed(0)      # the same initial weights for every training
    network = CostNet(feature_channels(CHANNELS))
    fit(network, samples, None, epochs=epochs, batch_size=len(samples), seed=3, lr=1e-2, loss="mse", **options)
    return network.state_dict()


@pytest.mark.slow  # five small trainings: about 1-3 s
def test_a_short_time_constant_keeps_the_last_weights_and_a_long_one_the_first_steps(samples):
    plain = trained(samples, 3)
    # one batch per epoch: one optimizer step each. A time constant far below a step is the last
    # weights themselves; one far above it never leaves the weights after the first step
    assert all(torch.equal(plain[key], value) for key, value in trained(samples, 3, average_epochs=1e-6).items())
    first_step = trained(samples, 1)
    slow = trained(samples, 3, average_epochs=1e9)
    for key, value in slow.items():
        if value.is_floating_point():
            torch.testing.assert_close(value, first_step[key], rtol=1e-5, atol=1e-6)
    # in between, the kept weights are a blend: neither the last nor the first step's
    middle = trained(samples, 3, average_epochs=1.0)
    weight = "body.dense2.weight"
    assert not torch.allclose(middle[weight], plain[weight]) and not torch.allclose(middle[weight], first_step[weight])


def test_a_bad_averaging_option_is_a_clear_error(samples):
    network = CostNet(feature_channels(CHANNELS))
    with pytest.raises(TerrexError, match="average epochs"):
        fit(network, samples, None, epochs=1, average_epochs=0)
