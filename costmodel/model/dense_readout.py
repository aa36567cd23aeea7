"""The readout circles of a ``terrex-fourier-v1`` tile on the CPU (``costmodel.model.dense``).

Layer 13 of the heading-aware network gives, per position, ``2M + 1`` own coefficients and ``G``
readout maps; a window's coefficients are its centre's own plus each readout map through a fixed
``(2G + 1)²`` stencil (``costmodel.model.fourier.readout_kernels``: the circles of radius 1 … G,
bilinear, so most of the stencil's taps are zero). :func:`readout_coefficients` does that for a
whole tile in one pass over its nonzero taps only, from the channels-last map the fused layers
leave (``costmodel.model.dense_kernels.fused_layers``), instead of a ``(2G + 1)²`` convolution over
a channel slice and an addition: the same products, summed in another order (float rounding).
"""

from __future__ import annotations

import numpy as np
import torch
from numba import njit


def stencil_taps(kernels: torch.Tensor) -> tuple[np.ndarray, np.ndarray]:
    """The nonzero taps of a readout stencil ``[J, G, 2G + 1, 2G + 1]``: int64 ``[T, 3]`` (readout
    map, row offset, column offset) and their float32 weights ``[T, J]``."""
    values = kernels.detach().cpu().numpy().astype(np.float32)
    where = np.argwhere(np.any(values != 0, axis=0))                    # [T, 3]: g, row, col
    weights = np.ascontiguousarray(values[:, where[:, 0], where[:, 1], where[:, 2]].T)
    return where.astype(np.int64), weights


@njit(cache=True, nogil=True)
def readout_coefficients(values: np.ndarray, count: int, reach: int, taps: np.ndarray, weights: np.ndarray,
                         out: np.ndarray) -> None:
    """``out[i, c, j]`` = ``values[i + G, c + G, j]`` + Σ over taps ``t`` of ``weights[t, j] ·
    values[i + row_t, c + col_t, count + g_t]``: ``values`` ``[R, C, count + G]`` (channels-last
    layer 13), ``taps`` ``[T, 3]`` and ``weights`` ``[T, count]`` (:func:`stencil_taps`) → ``out``
    ``[R - 2G, C - 2G, count]`` (channels-last, as the bins head reads its input fastest at K = 64:
    4.4 against 9.5 ms for a 253² tile on contiguous maps; at K = 16 the other way, 2.4 against 1.0)."""
    rows, cols = out.shape[0], out.shape[1]
    maps = values.shape[2] - count
    # each readout map as a plane, so the taps' loops run along contiguous columns
    planes = np.empty((maps, values.shape[0], values.shape[1]), dtype=np.float32)
    for i in range(values.shape[0]):
        for c in range(values.shape[1]):
            for g in range(maps):
                planes[g, i, c] = values[i, c, count + g]
    sums = np.empty((count, cols), dtype=np.float32)      # one output row, coefficient-major
    for i in range(rows):
        own = values[i + reach, reach:reach + cols]
        for j in range(count):
            row = sums[j]
            for c in range(cols):
                row[c] = own[c, j]
        for t in range(taps.shape[0]):
            # a slice, so the column index is a range's (non-negative: no wraparound check,
            # which would keep LLVM from vectorising)
            source = planes[taps[t, 0], i + taps[t, 1], taps[t, 2]:taps[t, 2] + cols]
            for j in range(count):
                weight = weights[t, j]
                row = sums[j]
                for c in range(cols):
                    row[c] += weight * source[c]
        for c in range(cols):
            for j in range(count):
                out[i, c, j] = sums[j, c]
