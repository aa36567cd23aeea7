"""Predictions of window samples run each distinct window once (``costmodel.learn.metrics``):
equal to running every window, for the thesis network and the heading-aware one (each sample
at its own heading), raw and adjusted, with the windows found once or per call."""

from __future__ import annotations

import numpy as np
import pytest
import torch
from tests.testkit.dense import randomise_statistics
from tests.testkit.heading import random_heading_model

from costmodel.learn.metrics import heading_inputs, network_costs, network_predictions, unique_windows
from costmodel.model.ensemble import EnsembleNet
from costmodel.model.features import feature_channels
from costmodel.model.network import CostNet


def crowded_windows(window: int, channels: int, seed: int = 0) -> torch.Tensor:
    """120 windows of 30 distinct ones (poses crowding cells), channels-last as samples are."""
    rng = np.random.default_rng(seed)
    distinct = rng.normal(size=(30, channels, window - 1, window - 1)).astype(np.float32)
    x = torch.from_numpy(distinct[rng.permutation(np.concatenate([np.arange(30), rng.integers(0, 30, 90)]))])
    return x.contiguous(memory_format=torch.channels_last)


def every_window(network, x: torch.Tensor, basis: torch.Tensor | None, raw: bool) -> np.ndarray:
    """The reference: each window through the network on its own batch row."""
    network.eval()
    with torch.inference_mode():
        return network_costs(network, x, basis, raw=raw).numpy()


def test_unique_windows_index_the_copies_bit_for_bit():
    x = crowded_windows(8, 5)
    distinct, index = unique_windows(x)
    assert distinct.shape[0] == 30 and index.shape == (120,)
    torch.testing.assert_close(distinct[index], x, rtol=0, atol=0)
    assert unique_windows(x[:0])[1].shape == (0,)


@pytest.mark.parametrize("raw", [False, True])
def test_the_thesis_network_gives_each_window_its_own_output(raw):
    torch.manual_seed(1)
    network = CostNet(feature_channels(["elevation", "a", "b"]))
    randomise_statistics(network)
    x = crowded_windows(8, len(network.input_channels))
    np.testing.assert_allclose(network_predictions(network, x, raw=raw), every_window(network, x, None, raw),
                               rtol=1e-5, atol=1e-6)


@pytest.mark.parametrize("raw", [False, True])
def test_the_heading_network_gives_each_sample_its_own_heading(raw):
    network = random_heading_model().network
    x = crowded_windows(14, len(network.input_channels))
    yaw = np.random.default_rng(2).uniform(-np.pi, np.pi, x.shape[0])   # copies of a window at other headings
    basis = heading_inputs(network, yaw)
    expected = every_window(network, x, basis, raw)
    np.testing.assert_allclose(network_predictions(network, x, basis, raw=raw), expected, rtol=1e-5, atol=1e-6)
    kept = unique_windows(x)
    np.testing.assert_allclose(network_predictions(network, x, basis, raw=raw, windows=kept), expected,
                               rtol=1e-5, atol=1e-6)
    assert np.unique(np.round(expected, 4)).size > 30          # the heading reaches each copy's cost


def test_ensembles_of_either_network_give_their_members_mean():
    heading = [random_heading_model(seed=k).network for k in range(2)]
    torch.manual_seed(3)
    thesis = [CostNet(feature_channels(["elevation", "a", "b"])) for _ in range(2)]
    for members, window in ((heading, 14), (thesis, 8)):
        for member in members:
            randomise_statistics(member)
        x = crowded_windows(window, len(members[0].input_channels))
        basis = heading_inputs(EnsembleNet(members), np.linspace(-3.0, 3.0, x.shape[0]))
        expected = np.mean([every_window(member, x, basis, False) for member in members], axis=0)
        np.testing.assert_allclose(network_predictions(EnsembleNet(members), x, basis), expected, rtol=1e-5)
