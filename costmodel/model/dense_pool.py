"""PReLU1 and the stride-1 2 × 2 max-pool of a CPU tile in one pass (``costmodel.model.dense_kernels``
runs it over a whole tile, ``costmodel.model.dense_gemm`` over each row strip's rows)."""

from __future__ import annotations

import numpy as np
from numba import njit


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
