"""Fused elementwise layers of whole-map scoring on the CPU (``costmodel.model.dense``).

Between its convolutions a ``terrex-cnn-v1`` tile runs PReLU, a 2 × 2 max-pool, a box average
and a last 1 × 1 layer: memory-bound passes that, as separate torch ops, each read and write
a whole activation map (2-4 MB a tile, beyond a core's L2). These kernels do them in one pass
each, on channels-last ``[rows, cols, channels]`` float32 arrays (one tile, batch 1), in the
calling thread (``nogil``: tiles run as parallel single-threaded tasks):

* ``prelu_max_pool`` (``costmodel.model.dense_pool``): PReLU, then the stride-1 2 × 2 max-pool,
  one read and one write;
* :func:`prelu_in_place`: PReLU over the conv output itself, no second map;
* :func:`box_prelu_dense`: dense1's bias, the box average, PReLU and the last 1 × 1 layer
  per output position from a row of column sums kept in L1, so neither the averaged map
  nor a second layer's input is ever written;

and :func:`fused_layers` runs a tile's layers with them between oneDNN's convolutions.
Batches of tiles (a GPU's) run the torch layers instead, :func:`max_pool_2x2` and
:func:`box_average` the elementwise ones of them.

PReLU here is ``x if x > 0 else a·x`` (per channel ``a``, any sign), max-pool the exact
maximum, the box average the sum of ``size²`` values times ``1 / size²``: the same arithmetic
as the torch layers up to the order of float additions (relative ~1e-7).
"""

from __future__ import annotations

from collections.abc import Callable

import numpy as np
import torch
import torch.nn.functional as F
from numba import njit

from costmodel.model.dense_gemm import STRIP_ROWS, conv2_dense1, gemm_scratch, sgemm_address
from costmodel.model.dense_pool import prelu_max_pool

# reassociation lets LLVM vectorise the dot products' sums over channels (their order changes
# the result by float rounding only); no other fast-math flag: NaN and inf keep their meaning
_SUMS = {"reassoc"}
# the steps of fused_layers, in order (its ``mark`` names): oneDNN's conv2 and dense1, or the strips
FUSED_STEPS = ("conv1", "prelu1_max_pool", "conv2", "prelu2", "dense1", "box_prelu3_dense2")
STRIP_STEPS = ("conv1", "pool_conv2_prelu2_dense1", "box_prelu3_dense2")
SEPARABLE_BOX = 7         # box averages of at least this many cells per side run as two 1-D passes


@njit(cache=True, nogil=True)
def prelu_in_place(values: np.ndarray, slope: np.ndarray) -> None:
    """PReLU of ``values`` ``[N, K]`` (positions × channels) in place, ``slope`` ``[K]``."""
    positions, channels = values.shape
    for n in range(positions):
        for c in range(channels):
            v = values[n, c]
            # a store of every value: a conditional one keeps LLVM from vectorising (5x slower)
            values[n, c] = v if v > 0 else slope[c] * v


@njit(cache=True, nogil=True, fastmath=_SUMS)
def box_prelu_dense(values: np.ndarray, size: int, bias: np.ndarray, slope: np.ndarray,
                    weight: np.ndarray, bias_out: np.ndarray, out: np.ndarray, extra: np.ndarray) -> None:
    """``out[i, j]`` = ``weight · PReLU(bias + mean of values[i:i+size, j:j+size] + extra[i, j]) + bias_out``:
    ``values`` ``[R, C, K]`` (a linear layer's output before its ``bias`` ``[K]``), ``slope``
    ``[K]``, ``weight`` ``[L, K]``, ``bias_out`` ``[L]`` → ``out`` ``[R-size+1, C'-size+1, L]``
    for ``C' ≤ C`` (columns beyond ``C'`` are not read: ``conv2_dense1``'s wrapped ones);
    ``extra`` ``[R-size+1, C'-size+1, K]`` a per-position term of the layer (a relief readout's
    into dense1), or empty ``[0, 0, K]`` for none."""
    channels = values.shape[2]
    rows, cols = values.shape[0], out.shape[1] + size - 1
    outputs = weight.shape[0]
    scale = np.float32(1.0) / np.float32(size * size)
    column = np.empty((cols, channels), dtype=np.float32)     # sums over ``size`` rows
    hidden = np.empty(channels, dtype=np.float32)
    for i in range(rows - size + 1):
        for j in range(cols):
            for c in range(channels):
                column[j, c] = values[i, j, c]
            for k in range(1, size):
                for c in range(channels):
                    column[j, c] += values[i + k, j, c]
        for j in range(cols - size + 1):
            for c in range(channels):
                hidden[c] = column[j, c]
            for k in range(1, size):
                for c in range(channels):
                    hidden[c] += column[j + k, c]
            for c in range(channels):
                hidden[c] = hidden[c] * scale + bias[c]
            if extra.shape[0]:
                for c in range(channels):
                    hidden[c] += extra[i, j, c]
            for c in range(channels):
                h = hidden[c]
                hidden[c] = h if h > 0 else slope[c] * h
            for m in range(outputs):
                total = np.float32(0.0)
                for c in range(channels):
                    total += weight[m, c] * hidden[c]
                out[i, j, m] = total + bias_out[m]


def fused_layers(x: torch.Tensor, params: dict[str, torch.Tensor], arrays: dict[str, np.ndarray],
                 box: int, mark: Callable[[str], None] | None = None,
                 extra: Callable[[], np.ndarray] | None = None) -> torch.Tensor:
    """Layers conv1 to dense2 of one CPU tile ``x`` ``[1, C, R, Q]`` of corner features
    (channels-last) → ``[1, L, R - w + 2, Q - w + 2]`` for windows of ``w`` cells: ``params`` the folded layers of ``DenseScorer.params``,
    ``arrays`` their PReLU slopes, dense1's bias and dense2 as arrays, ``box`` the average's
    side. Every map stays channels-last. With ``arrays["conv2_taps"]`` and ``["dense1"]``
    (:func:`~costmodel.model.dense_gemm.gemm_operands`, where MKL's SGEMM is found) PReLU1 and the
    max-pool, conv2, PReLU2 and dense1 run in L2-sized row strips (``costmodel.model.dense_gemm``); without them
    conv2 is oneDNN's convolution, PReLU2 a pass over its output, and dense1 oneDNN's own
    pointwise convolution (0.84 ms for a 64 → 32 layer over 130² positions against 1.35 ms for
    ``F.conv2d`` and 1.46 ms for ``torch.mm``); dense1's bias is added after the box average.
    ``mark``: called with each step's name (:func:`fused_steps`) as it ends
    (``bench/dense_layers.py`` times the steps with it). ``extra``: gives a per-position term of
    dense1 after its box average, ``[R - w + 2, Q - w + 2, K]`` (``box_prelu_dense``)."""
    mark = mark or _no_mark
    first = _channels_last(F.conv2d(x, params["w1"], params["b1"]))
    mark("conv1")
    if "conv2_taps" in arrays:
        taps = arrays["conv2_taps"]
        hidden = np.empty((first.shape[0] - taps.shape[0], first.shape[1] - 1, arrays["dense1"].shape[1]),
                          dtype=np.float32)
        address = sgemm_address()
        assert address is not None
        conv2_dense1(address, first, arrays["a1"], taps, arrays["b2"], arrays["a2"], arrays["dense1"], STRIP_ROWS,
                     hidden, *gemm_scratch())
        rows, cols = hidden.shape[0], hidden.shape[1] - taps.shape[1] + 1      # without the wrapped columns
        mark("pool_conv2_prelu2_dense1")
    else:
        pooled = np.empty((first.shape[0] - 1, first.shape[1] - 1, first.shape[2]), dtype=np.float32)
        prelu_max_pool(first, arrays["a1"], pooled)
        mark("prelu1_max_pool")
        second = _channels_last(F.conv2d(torch.from_numpy(pooled)[None].permute(0, 3, 1, 2), params["w2"], params["b2"]))
        mark("conv2")
        rows, cols, width = second.shape
        prelu_in_place(second.reshape(rows * cols, width), arrays["a2"])
        mark("prelu2")
        hidden = _channels_last(torch.ops.mkldnn._convolution_pointwise(
            torch.from_numpy(second)[None].permute(0, 3, 1, 2), params["w3"], None, [0, 0], [1, 1], [1, 1], 1,
            "none", [], ""))
        mark("dense1")
    out = np.empty((rows - box + 1, cols - box + 1, arrays["w4"].shape[0]), dtype=np.float32)
    added = np.zeros((0, 0, hidden.shape[2]), dtype=np.float32) if extra is None else extra()
    box_prelu_dense(hidden, box, arrays["b3"], arrays["a3"], arrays["w4"], arrays["b4"], out, added)
    mark("box_prelu3_dense2")
    return torch.from_numpy(out)[None].permute(0, 3, 1, 2)


def fused_steps(arrays: dict[str, np.ndarray]) -> tuple[str, ...]:
    """The steps :func:`fused_layers` marks with these ``arrays``, in order."""
    return STRIP_STEPS if "conv2_taps" in arrays else FUSED_STEPS


def _no_mark(step: str) -> None:
    """:func:`fused_layers`' default ``mark``: nothing."""


def _channels_last(x: torch.Tensor) -> np.ndarray:
    """The one map of ``x`` ``[1, C, H, W]`` as a C-contiguous ``[H, W, C]`` array (a view of
    a channels-last tensor's memory)."""
    return np.ascontiguousarray(x.contiguous(memory_format=torch.channels_last)[0].permute(1, 2, 0).numpy())


# --- the torch layers (batches of tiles) ------------------------------------------------------

def box_average(x: torch.Tensor, size: int) -> torch.Tensor:
    """Mean over every ``size × size`` block (unpadded): one 2-D pass for small blocks, two
    separable 1-D passes from ``SEPARABLE_BOX`` cells on (measured: at 3 × 3 the 2-D pass takes
    a third of the time of two 1-D passes, at 11 × 11 twice their time)."""
    if size == 1:
        return x
    if size < SEPARABLE_BOX:
        return _shifted_sum(_shifted_sum(x, size, 2), size, 3) * (1.0 / (size * size))
    return F.avg_pool2d(F.avg_pool2d(x, (size, 1), stride=1), (1, size), stride=1)


def _shifted_sum(x: torch.Tensor, size: int, dim: int) -> torch.Tensor:
    """Sum of ``size`` consecutive entries along ``dim`` (unpadded), as ``size - 1`` additions
    of shifted views: elementwise passes that keep the channels-last layout (measured on a 32 ×
    127² channels-last map: 0.51 ms for a 3 × 3 box against ``avg_pool2d``'s 0.78 ms)."""
    length = x.shape[dim] - size + 1
    total = x.narrow(dim, 0, length)
    for shift in range(1, size):
        total = total + x.narrow(dim, shift, length)
    return total


def max_pool_2x2(x: torch.Tensor) -> torch.Tensor:
    """``max_pool2d(x, 2, stride=1)`` as two maxima of shifted views (rows, then columns): the
    same values (a maximum is exact), 0.18 ms for a 32 × 132² map against ``max_pool2d``'s
    0.85 ms on channels-last input (10.8 ms on NCHW)."""
    rows = torch.maximum(x[:, :, :-1, :], x[:, :, 1:, :])
    return torch.maximum(rows[:, :, :, :-1], rows[:, :, :, 1:])
