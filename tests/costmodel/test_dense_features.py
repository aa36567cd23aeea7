"""The dense path's channels-last corner features are compute_features' values, bit for bit,
unknown cells (NaN, infinities) and any layer order and scale included; the fused layers mark
their steps in order."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from costmodel.core.errors import MapError
from costmodel.model.dense import DenseScorer
from costmodel.model.dense_features import channels_last_features
from costmodel.model.dense_kernels import fused_layers, fused_steps
from costmodel.model.features import compute_features
from tests.testkit.dense import random_model


@pytest.mark.parametrize("channels, scales", [(["elevation", "a", "b"], None),
                                              (["a", "elevation"], {"a": 0.3}),
                                              (["elevation"], None),
                                              (["roughness", "b"], {"roughness": 2.5, "b": 0.02})])
def test_channels_last_features_equal_compute_features_bit_for_bit(channels, scales):
    rng = np.random.default_rng(7)
    cells = rng.standard_normal((len(channels), 23, 31)).astype(np.float32) * np.float32(3)
    cells[0, 4, 5] = np.nan
    cells[-1, 10, 0] = np.inf
    cells[-1, 22, 30] = -np.inf
    cells[:, 15, 15] = np.nan
    expected = compute_features(cells, channels, 0.075, scales)
    got = channels_last_features(cells, channels, 0.075, scales)
    assert got.shape == expected.shape[1:] + expected.shape[:1] and got.dtype == np.float32
    assert got.flags.c_contiguous
    np.testing.assert_array_equal(got.transpose(2, 0, 1), expected)
    assert (got[3:5, 4:6, 0] == 0).all()               # layer 0's corners around its unknown cell: filled


def test_channels_last_features_reject_what_compute_features_rejects():
    with pytest.raises(MapError, match="expected"):
        channels_last_features(np.zeros((2, 5, 5), np.float32), ["elevation"], 0.1)
    with pytest.raises(MapError, match="at least 2"):
        channels_last_features(np.zeros((1, 1, 5), np.float32), ["elevation"], 0.1)


def test_fused_layers_mark_each_step_in_order():
    model = random_model(["elevation", "a", "b"], 8)
    scorer = DenseScorer(model.network, 8)
    tile = torch.randn(1, 5, 20, 24).contiguous(memory_format=torch.channels_last)
    marks: list[str] = []
    with torch.inference_mode():
        marked = fused_layers(tile, scorer.params, scorer.kernel_params, scorer.pool_box, marks.append)
        plain = fused_layers(tile, scorer.params, scorer.kernel_params, scorer.pool_box)
    assert tuple(marks) == fused_steps(scorer.kernel_params)
    np.testing.assert_array_equal(marked.numpy(), plain.numpy())
