"""Fused elementwise layers of whole-map scoring on the CPU (``costmodel.model.dense``).

Between its convolutions a ``terrex-cnn-v1`` tile runs PReLU, a 2 × 2 max-pool, a box average
and a last 1 × 1 layer: memory-bound passes that, as separate torch ops, each read and write
a whole activation map (2-4 MB a tile, beyond a core's L2). These kernels do them in one pass
each, on channels-last ``[rows, cols, channels]`` float32 arrays (one tile, batch 1), in the
calling thread (``nogil``: tiles run as parallel single-threaded tasks):

* :func:`prelu_max_pool`: PReLU, then the stride-1 2 × 2 max-pool, one read and one write;
* :func:`prelu_in_place`: PReLU over the conv output itself, no second map;
* :func:`box_prelu_dense`: dense1's bias, the box average, PReLU and the last 1 × 1 layer
  per output position from a row of column sums kept in L1, so neither the averaged map
  nor a second layer's input is ever written.

PReLU here is ``x if x > 0 else a·x`` (per channel ``a``, any sign), max-pool the exact
maximum, the box average the sum of ``size²`` values times ``1 / size²``: the same arithmetic
as the torch layers up to the order of float additions (relative ~1e-7).
"""

from __future__ import annotations

import numpy as np
from numba import njit

# reassociation lets LLVM vectorise the dot products' sums over channels (their order changes
# the result by float rounding only); no other fast-math flag: NaN and inf keep their meaning
_SUMS = {"reassoc"}


@njit(cache=True, nogil=True)
def prelu_max_pool(values: np.ndarray, slope: np.ndarray, out: np.ndarray) -> None:
    """``out[i, j, c]`` = the maximum of PReLU(``values``) over rows ``i, i+1`` and columns
    ``j, j+1``: ``values`` ``[R, C, K]`` → ``out`` ``[R-1, C-1, K]``, ``slope`` ``[K]``."""
    rows, cols, channels = values.shape
    column = np.empty((cols, channels), dtype=np.float32)     # max over the two rows
    for i in range(rows - 1):
        for j in range(cols):
            for c in range(channels):
                top, bottom = values[i, j, c], values[i + 1, j, c]
                top = top if top > 0 else slope[c] * top
                bottom = bottom if bottom > 0 else slope[c] * bottom
                column[j, c] = top if top > bottom else bottom
        for j in range(cols - 1):
            for c in range(channels):
                left, right = column[j, c], column[j + 1, c]
                out[i, j, c] = left if left > right else right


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
                    weight: np.ndarray, bias_out: np.ndarray, out: np.ndarray) -> None:
    """``out[i, j]`` = ``weight · PReLU(bias + mean of values[i:i+size, j:j+size]) + bias_out``:
    ``values`` ``[R, C, K]`` (a linear layer's output before its ``bias`` ``[K]``), ``slope``
    ``[K]``, ``weight`` ``[L, K]``, ``bias_out`` ``[L]`` → ``out`` ``[R-size+1, C-size+1, L]``."""
    rows, cols, channels = values.shape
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
                h = hidden[c] * scale + bias[c]
                hidden[c] = h if h > 0 else slope[c] * h
            for m in range(outputs):
                total = np.float32(0.0)
                for c in range(channels):
                    total += weight[m, c] * hidden[c]
                out[i, j, m] = total + bias_out[m]
