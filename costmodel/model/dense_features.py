"""Corner features of a whole-map tile, written channels-last in one pass (``costmodel.model.dense``).

:func:`costmodel.model.features.compute_features` is the definition: numpy passes over
``[C, h, w]`` planes with their temporaries, then a ``[Cf, h-1, w-1]`` stack that a tile's
first convolution copies again into its channels-last layout. :func:`channels_last_features`
computes the same values with the same float32 operations in the same order (so bitwise the
same, NaN filling included) straight into ``[h-1, w-1, Cf]``, the layout oneDNN's
convolutions read. Measured on one 126 × 168 w = 8 tile of three layers (a 512² map's, for two
threads; thread CPU time, interleaved, load 32): 0.53 ms for the features and the layout copy
against 0.18 ms; the whole 512² costmap 0.95 × the CPU time on two threads, 0.92 × on one
(docs/performance.md, "round 11").
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence

import numpy as np
from numba import njit

from costmodel.core.errors import MapError
from costmodel.core.terrain_map import ELEVATION
from costmodel.model.features import DEFAULT_SCALES, ELEVATION_FEATURES


@njit(cache=True, nogil=True)
def _corner_features(cells: np.ndarray, elevation: np.ndarray, factor: np.ndarray, out: np.ndarray) -> None:
    """``out`` ``[h-1, w-1, Cf]`` from ``cells`` ``[C, h, w]``: layer ``k`` gives three
    channels (slopes along x and y, twist; times ``factor[k]`` = 1 / 2r) where
    ``elevation[k]``, else one (the mean of its four cells; ``factor[k]`` = scale / 4). Row by
    row: each channel's row into a buffer (contiguous, so LLVM vectorises it), then the
    buffer interleaved into the channels-last row."""
    layers, rows, cols = cells.shape
    width = out.shape[2]
    zero = np.float32(0.0)
    row = np.empty((width, cols - 1), dtype=np.float32)
    for i in range(rows - 1):
        channel = 0
        for k in range(layers):
            f = factor[k]
            top, bottom = cells[k, i], cells[k, i + 1]
            if elevation[k]:
                for j in range(cols - 1):
                    z00, z01, z10, z11 = top[j], top[j + 1], bottom[j], bottom[j + 1]
                    known = np.isfinite(z00) & np.isfinite(z01) & np.isfinite(z10) & np.isfinite(z11)
                    row[channel, j] = ((z01 - z00) + (z11 - z10)) * f if known else zero
                    row[channel + 1, j] = ((z10 - z00) + (z11 - z01)) * f if known else zero
                    row[channel + 2, j] = ((z00 - z01) - (z10 - z11)) * f if known else zero
                channel += 3
            else:
                for j in range(cols - 1):
                    z00, z01, z10, z11 = top[j], top[j + 1], bottom[j], bottom[j + 1]
                    known = np.isfinite(z00) & np.isfinite(z01) & np.isfinite(z10) & np.isfinite(z11)
                    row[channel, j] = ((z00 + z01) + (z10 + z11)) * f if known else zero
                channel += 1
        for j in range(cols - 1):
            for c in range(width):
                out[i, j, c] = row[c, j]


def channels_last_features(cells: np.ndarray, channels: Sequence[str], resolution: float,
                           scales: Mapping[str, float] | None = None) -> np.ndarray:
    """:func:`~costmodel.model.features.compute_features` of ``cells`` ``[C, h, w]`` (float32,
    layers ``channels``, NaN unknown) as a C-contiguous float32 ``[h-1, w-1, Cf]`` array."""
    cells = np.ascontiguousarray(cells, dtype=np.float32)
    if cells.ndim != 3 or cells.shape[0] != len(channels):
        raise MapError(f"expected [{len(channels)}, h, w] cells, got shape {cells.shape}")
    if cells.shape[1] < 2 or cells.shape[2] < 2:
        raise MapError(f"features need at least 2 × 2 cells, got {cells.shape[1:]}")
    scales = dict(DEFAULT_SCALES if scales is None else scales)
    elevation = np.array([channel == ELEVATION for channel in channels])
    # the same float32 factors compute_features multiplies by
    factor = np.array([np.float32(0.5 / resolution) if channel == ELEVATION
                       else np.float32(0.25 * scales.get(channel, 1.0)) for channel in channels], dtype=np.float32)
    width = int(elevation.sum()) * len(ELEVATION_FEATURES) + int((~elevation).sum())
    out = np.empty((cells.shape[1] - 1, cells.shape[2] - 1, width), dtype=np.float32)
    _corner_features(cells, elevation, factor, out)
    return out
