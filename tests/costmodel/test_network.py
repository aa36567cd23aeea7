"""The regressor and its input features: layer numbering, freezing, adapter, feature semantics."""

from __future__ import annotations

import numpy as np
import pytest
import torch
from torch import nn

from costmodel.core.errors import MapError, ModelError
from costmodel.model.features import compute_features, feature_channels, unknown_cells
from costmodel.model.network import Architecture, CostNet, check_window, name_aware_adapter
from costmodel.model.samples import cell_windows, corner_windows, window_start, windows_on_map

CHANNELS = ["elevation", "a", "b"]
FEATURES = feature_channels(CHANNELS)


def test_feature_channel_names():
    assert FEATURES == ["elevation.dx", "elevation.dy", "elevation.dxy", "a", "b"]
    assert feature_channels(["elevation"]) == ["elevation.dx", "elevation.dy", "elevation.dxy"]
    with pytest.raises(MapError):
        feature_channels(["a", "a"])


def test_features_ignore_an_elevation_offset_but_keep_slope():
    rows, cols = np.mgrid[0:12, 0:10].astype(np.float32)
    resolution = 0.1
    z = 0.03 * cols + 0.05 * rows                      # a plane rising 3 cm per column, 5 cm per row
    cells = np.stack([z, np.full_like(z, 25.0), np.full_like(z, -50.0)])
    features = compute_features(cells, CHANNELS, resolution)
    assert features.shape == (5, 11, 9)
    np.testing.assert_allclose(features[0], 0.03 / resolution, rtol=1e-5)   # dz/dx
    np.testing.assert_allclose(features[1], 0.05 / resolution, rtol=1e-5)   # dz/dy
    np.testing.assert_allclose(features[2], 0.0, atol=1e-5)                 # a plane has no twist
    np.testing.assert_allclose(features[3], 0.5)                            # a / 50
    np.testing.assert_allclose(features[4], -1.0)
    shifted = cells.copy()
    shifted[0] += 7.0
    np.testing.assert_allclose(compute_features(shifted, CHANNELS, resolution), features, atol=1e-4)


def test_features_of_a_single_raised_cell():
    z = np.zeros((2, 2), dtype=np.float32)
    z[1, 1] = 0.2
    features = compute_features(z[None], ["elevation"], 0.1)
    np.testing.assert_allclose(features[:, 0, 0], [1.0, 1.0, 1.0], rtol=1e-6)


def test_unknown_cells_zero_the_features_that_touch_them():
    cells = np.random.default_rng(0).normal(size=(3, 6, 7)).astype(np.float32)
    cells[0, 2, 3] = np.nan
    cells[1, 4, 0] = np.inf
    features = compute_features(cells, CHANNELS, 0.075)
    assert np.isfinite(features).all()
    assert (features[:3, 1:3, 2:4] == 0).all()        # the four corners of elevation cell (2, 3)
    assert (features[3, 3:5, 0] == 0).all()            # corners of the a-cell (4, 0)
    assert features[:3, 0, 0].any() and features[4, 3, 0] != 0   # the b layer is unaffected
    assert unknown_cells(cells).sum() == 2


def test_window_features_equal_whole_map_features_at_every_border():
    rng = np.random.default_rng(1)
    cells = rng.normal(size=(3, 20, 17)).astype(np.float32)
    cells[:, 5, 5] = np.nan
    whole = compute_features(cells, CHANNELS, 0.075)
    for window in (6, 8, 9, 16):
        rows, cols = np.meshgrid(np.arange(20), np.arange(17), indexing="ij")
        rows, cols = rows.ravel(), cols.ravel()
        keep = windows_on_map(rows, cols, (20, 17), window)
        rows, cols = rows[keep], cols[keep]
        alone = compute_features(cell_windows(cells, rows, cols, window), CHANNELS, 0.075)
        np.testing.assert_array_equal(alone, corner_windows(whole, rows, cols, window))
        assert rows.min() == window // 2 and rows.max() == 20 - window + window // 2


def test_centre_convention_for_even_windows():
    assert window_start(10, 8) == 6          # rows 6..13: cell 10 is index 4 = w//2
    assert window_start(10, 7) == 7          # rows 7..13: the true centre
    cells = np.arange(100, dtype=np.float32).reshape(1, 10, 10)
    window = cell_windows(cells, np.array([5]), np.array([4]), 8)[0, 0]
    assert window[4, 4] == cells[0, 5, 4] and window[0, 0] == cells[0, 1, 0]


def test_layers_are_numbered_as_the_thesis_counts_them():
    net = CostNet(FEATURES)
    layers = net.layer_list()
    assert [number for number, _, _ in layers] == list(range(1, 14))
    kinds = [type(layer).__name__ for _, _, layer in layers]
    assert kinds == ["Conv2d", "BatchNorm2d", "PReLU", "MaxPool2d", "Conv2d", "BatchNorm2d", "PReLU", "Dropout",
                     "GlobalAveragePool", "Linear", "PReLU", "Dropout", "Linear"]
    assert all(layer.padding == (0, 0) for _, _, layer in layers if isinstance(layer, nn.Conv2d))


@pytest.mark.parametrize("count, frozen_names", [(4, {"conv1", "bn1", "prelu1"}),
                                                  (8, {"conv1", "bn1", "prelu1", "conv2", "bn2", "prelu2"})])
def test_freeze_first_freezes_those_layers_and_keeps_their_batchnorm_in_eval(count, frozen_names):
    net = CostNet(["elevation.dx", "elevation.dy", "elevation.dxy"], adapter_from=FEATURES)
    net.freeze_first(count)
    for _, name, layer in net.layer_list():
        for parameter in layer.parameters():
            assert parameter.requires_grad == (name not in frozen_names), name
    assert all(p.requires_grad for p in net.adapter.parameters())
    net.train()
    assert not net.body.bn1.training and net.body.drop2.training
    assert net.body.bn2.training == (count < 6)
    net.freeze_first(0)
    net.train()
    assert net.body.bn1.training and all(p.requires_grad for p in net.parameters())
    with pytest.raises(ModelError):
        net.freeze_first(14)


def test_name_aware_adapter_is_identity_for_shared_names_and_zero_otherwise():
    adapter = name_aware_adapter(FEATURES, ["elevation.dx", "elevation.dy", "elevation.dxy", "intensity"])
    weight = adapter.weight[:, :, 0, 0].detach().numpy()
    expected = np.zeros((4, 5), dtype=np.float32)
    expected[0, 0] = expected[1, 1] = expected[2, 2] = 1.0
    np.testing.assert_array_equal(weight, expected)
    assert not adapter.bias.detach().any()


@pytest.mark.parametrize("window", [6, 8, 16])
def test_one_network_scores_any_window_of_at_least_six_cells(window):
    torch.manual_seed(0)
    net = CostNet(FEATURES).eval()
    x = 50.0 * torch.randn(9, len(FEATURES), window - 1, window - 1)
    costs = net(x)
    assert costs.shape == (9,) and bool((costs > 0).all()) and bool(torch.isfinite(costs).all())


def test_windows_below_six_cells_are_refused():
    assert check_window(6) == 6
    for window in (5, 0, 6.0, True):
        with pytest.raises(ModelError):
            check_window(window)


def test_costs_are_positive_and_never_above_c_max():
    torch.manual_seed(1)
    net = CostNet(FEATURES, Architecture(c_max=10.0)).eval()
    with torch.no_grad():
        net.body.dense2.bias.fill_(net.architecture.raw_log_cost(2.5))
        costs = net(torch.zeros(1, len(FEATURES), 7, 7))
        wild = net(1e4 * torch.randn(64, len(FEATURES), 7, 7))
    assert float(costs[0]) == pytest.approx(2.5, rel=0.05)
    assert bool((wild > 0).all()) and bool((wild <= 10.0).all())
    with pytest.raises(ModelError):
        Architecture(c_max=0.0)
