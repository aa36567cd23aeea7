"""The shrink fall-back undone (costmodel.learn.fallback.unshrink_network): the network as its
fit left it, which bench/floor_curve.py scores beside the shrunk one from the same training."""

from __future__ import annotations

import copy

import numpy as np
import pytest
import torch
from tests.testkit.dense import random_model
from tests.testkit.heading import random_heading_model

from costmodel.core.errors import TerrexError
from costmodel.learn.fallback import shrink_network, unshrink_network
from costmodel.learn.metrics import heading_inputs, network_predictions
from costmodel.model.fourier import FourierNet


def raw_outputs(network, rng: np.random.Generator, window: int) -> np.ndarray:
    x = torch.from_numpy(rng.normal(size=(30, len(network.input_channels), window, window)).astype(np.float32))
    basis = heading_inputs(network, rng.uniform(-np.pi, np.pi, 30)) if isinstance(network, FourierNet) else None
    return network_predictions(network, x, basis, raw=True).astype(np.float64)


@pytest.mark.parametrize("kind", ["terrex-cnn-v1", "terrex-fourier-v1"])
def test_unshrinking_restores_the_networks_outputs(kind):
    model = random_heading_model() if kind == "terrex-fourier-v1" else random_model(["elevation", "a"], 15)
    network, window = model.network, model.window
    before = raw_outputs(network, np.random.default_rng(1), window)
    level, alpha = 1.7, 0.35
    shrunk = copy.deepcopy(network)
    shrink_network(shrunk, level, alpha)
    assert not np.allclose(raw_outputs(shrunk, np.random.default_rng(1), window), before, atol=1e-3)
    unshrink_network(shrunk, level, alpha)
    np.testing.assert_allclose(raw_outputs(shrunk, np.random.default_rng(1), window), before, rtol=1e-5, atol=1e-5)


def test_the_constant_cannot_be_unshrunk():
    with pytest.raises(TerrexError, match="cannot be undone"):
        unshrink_network(random_model(["elevation"], 15).network, 1.0, 0.0)
