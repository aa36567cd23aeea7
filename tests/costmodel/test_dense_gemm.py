"""The CPU tiles' own layers against torch's: PReLU1 + max-pool, conv2, PReLU2 and dense1 in L2 row
strips through MKL's SGEMM (``costmodel.model.dense_gemm``), any strip size, kernel shape and PReLU slope, and the
heading-aware readout over its stencil's nonzero taps (``costmodel.model.dense_readout``)."""

from __future__ import annotations

import numpy as np
import pytest
import torch
import torch.nn.functional as F

from costmodel.model.dense import DenseScorer
from costmodel.model.dense_gemm import conv2_dense1, gemm_operands, gemm_scratch, sgemm_address
from costmodel.model.dense_kernels import fused_layers
from costmodel.model.dense_readout import readout_coefficients, stencil_taps
from costmodel.model.fourier import readout_kernels
from tests.testkit.dense import random_model

needs_sgemm = pytest.mark.skipif(sgemm_address() is None, reason="this torch build exports no MKL SGEMM")


@needs_sgemm
@pytest.mark.parametrize("kernel, strip", [((2, 2), 1), ((2, 2), 3), ((2, 2), 8), ((2, 2), 64), ((3, 2), 5)])
def test_strips_equal_the_pool_convolution_prelu_and_pointwise_layer(kernel, strip):
    rng = np.random.default_rng(3)
    conv1 = rng.standard_normal((24, 20, 16), dtype=np.float32)
    slope1 = rng.uniform(-1.5, 1.5, 16).astype(np.float32)              # either sign, above 1 too
    weight = torch.from_numpy(rng.standard_normal((24, 16, *kernel), dtype=np.float32))
    bias = rng.standard_normal(24, dtype=np.float32)
    slope = rng.uniform(-1.5, 1.5, 24).astype(np.float32)
    dense = torch.from_numpy(rng.standard_normal((8, 24, 1, 1), dtype=np.float32))
    x = F.max_pool2d(F.prelu(torch.from_numpy(conv1).permute(2, 0, 1)[None], torch.from_numpy(slope1)), 2, stride=1)
    expected = F.conv2d(F.prelu(F.conv2d(x, weight, torch.from_numpy(bias)), torch.from_numpy(slope)), dense)
    taps, dense_matrix = gemm_operands(weight, dense)
    rows = 23 - kernel[0] + 1
    hidden = np.full((rows, 19, 8), np.nan, dtype=np.float32)
    address = sgemm_address()
    assert address is not None
    conv2_dense1(address, conv1, slope1, taps, bias, slope, dense_matrix, strip, hidden, *gemm_scratch())
    valid = 19 - kernel[1] + 1
    scale = float(expected.abs().max())                # sums of ~100 products: rounding is relative to it
    np.testing.assert_allclose(hidden[:, :valid].transpose(2, 0, 1), expected[0].numpy(), rtol=1e-5, atol=1e-6 * scale)
    assert np.isfinite(hidden).all()          # the wrapped columns written too: nothing left unset


@needs_sgemm
@pytest.mark.parametrize("window", [8, 16])
def test_a_tile_through_the_strips_equals_it_through_onednn(window):
    model = random_model(["elevation", "a", "b"], window)
    strips = DenseScorer(model.network, window)
    onednn = DenseScorer(model.network, window)
    assert "conv2_taps" in strips.kernel_params
    for name in ("conv2_taps", "dense1"):
        del onednn.kernel_params[name]
    tile = torch.randn(1, 5, 41, 33).contiguous(memory_format=torch.channels_last)
    with torch.inference_mode():
        got = fused_layers(tile, strips.params, strips.kernel_params, strips.pool_box)
        expected = fused_layers(tile, onednn.params, onednn.kernel_params, onednn.pool_box)
    assert got.shape == expected.shape == (1, 1, 43 - window, 35 - window)
    np.testing.assert_allclose(got.numpy(), expected.numpy(), rtol=1e-5, atol=1e-6)


@pytest.mark.parametrize("reach, harmonics", [(1, 0), (2, 1), (3, 2)])
def test_readout_over_nonzero_taps_equals_the_stencil_convolution(reach, harmonics):
    kernels = torch.from_numpy(readout_kernels(reach, harmonics)).float()
    count = 2 * harmonics + 1
    taps, weights = stencil_taps(kernels)
    assert len(taps) == int((kernels != 0).any(dim=0).sum())      # the taps are the stencil's nonzero positions
    layer = torch.randn(1, count + reach, 17, 22)
    expected = layer[:, :count, reach:17 - reach, reach:22 - reach] + F.conv2d(layer[:, count:], kernels)
    out = np.empty((17 - 2 * reach, 22 - 2 * reach, count), dtype=np.float32)
    readout_coefficients(np.ascontiguousarray(layer[0].permute(1, 2, 0).numpy()), count, reach, taps, weights, out)
    np.testing.assert_allclose(out.transpose(2, 0, 1), expected[0].numpy(), rtol=1e-5, atol=1e-6)
