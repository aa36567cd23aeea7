"""The numba kernel of a stacked heading-aware classifier's costmap (``costmodel.model.stacked``):
per cell and heading bin the stack's logit ``a · clip(z) + w · f + b``, with the network's score
``z`` the bin's Fourier series of the coefficient map and the features ``f`` of
``costmodel.model.heading_features`` made in the same pass, and with ``least`` only the least
over the bins — so no ``[K, H, W]`` of scores or of the linear part is ever stored.

The features' reads are ``costmodel.model.heading_kernels``' (its :func:`plan`, bilinear rule and
strip extremes, shared so that a pose and a costmap cell do one arithmetic); what differs is the
order of the sum: each feature's term is added to a row buffer in its own loop over the row's
columns (simple loops LLVM vectorises), and a feature of weight 0 is skipped whole (the 7-feature
stack has no weight on the diagonals: their four corner reads are not made). The sum is float32
where ``dense_band`` sums in float64; the two differ by a float32 rounding of the logit.
"""

from __future__ import annotations

import numpy as np
from numba import njit

from costmodel.model.heading_kernels import _bilinear, _strip_extremes, plan


@njit(cache=True, nogil=True)
def stack_band(padded, margin, row0, cos, sin, ahead, middle, corners, weights, intercept, score_weight,
               coefficients, basis, z_floor, z_ceiling, least, out):
    """Rows ``row0 … row0 + out.shape[1] − 1`` of the map: into ``out[k]`` the logit of bin ``k``
    (``cos[k]``, ``sin[k]``; ``basis[k]`` its Fourier basis), or with ``least`` the least over the
    bins into ``out[0]`` (NaN where the coefficient map is: a cell scored in no bin). ``padded``,
    ``margin``, ``ahead``, ``middle``, ``corners``: the ``FeatureFields``; ``weights`` ``[9]`` and
    ``intercept`` the linear part, ``score_weight`` ``a``; ``coefficients`` float32 ``[J, H, W]``,
    ``basis`` float32 ``[K, J]``; the score clipped to ``[z_floor, z_ceiling]`` (NaN kept)."""
    count, rows, width = cos.size, out.shape[1], out.shape[2]
    terms = coefficients.shape[0]
    n = ahead.size
    scratch = np.empty((4, width), dtype=np.float32)
    acc = np.empty(width, dtype=np.float32)
    best = np.empty((2, width), dtype=np.float32)    # the least so far, in turns (heading_kernels' rule)
    reads = np.empty((4, width), dtype=np.float32)   # the level at the footprint's corners
    diagonal = np.float32(corners[2])
    plans = [plan(cos[k], sin[k], ahead, middle, corners) for k in range(count)]
    w = weights.astype(np.float32)
    a, b = np.float32(score_weight), np.float32(intercept)
    lo, hi = np.float32(z_floor), np.float32(z_ceiling)
    mid_used = w[5] != 0 or w[6] != 0
    corners_used = w[7] != 0 or w[8] != 0
    for row in range(rows):
        r = row0 + row + margin
        gx, gy = padded[0, r, margin:margin + width], padded[1, r, margin:margin + width]
        roughness, level = padded[2, r, margin:margin + width], padded[3, r, margin:margin + width]
        for k in range(count):
            whole, frac = plans[k]
            kcos, ksin = np.float32(cos[k]), np.float32(sin[k])
            source = coefficients[0, row0 + row]
            weight = basis[k, 0]
            for col in range(width):
                acc[col] = weight * source[col]
            for j in range(1, terms):
                source = coefficients[j, row0 + row]
                weight = basis[k, j]
                for col in range(width):
                    acc[col] += weight * source[col]
            for col in range(width):
                z = acc[col]
                z = lo if z < lo else hi if z > hi else z         # NaN stays NaN
                acc[col] = (a * z + b + w[2] * roughness[col] + w[0] * abs(gx[col] * kcos + gy[col] * ksin)
                            + w[1] * abs(-gx[col] * ksin + gy[col] * kcos))
            high, low = _strip_extremes(padded, r, margin, width, n, whole, frac, scratch)
            up, down = scratch[high], scratch[low]
            for col in range(width):
                acc[col] += w[3] * (up[col] - level[col]) + w[4] * (level[col] - down[col])
            if mid_used:
                i, j = r + whole[n, 0], margin + whole[n, 1]
                fr, fc = frac[n, 0], frac[n, 1]
                g0, g1 = padded[0, i, j:j + width + 1], padded[0, i + 1, j:j + width + 1]
                h0, h1 = padded[1, i, j:j + width + 1], padded[1, i + 1, j:j + width + 1]
                s0, s1 = padded[2, i, j:j + width + 1], padded[2, i + 1, j:j + width + 1]
                for col in range(width):
                    slope = abs(_bilinear(g0, g1, col, fr, fc) * kcos + _bilinear(h0, h1, col, fr, fc) * ksin)
                    acc[col] += w[5] * slope + w[6] * _bilinear(s0, s1, col, fr, fc)
            if corners_used:
                for q in range(4):
                    i, j = r + whole[n + 1 + q, 0], margin + whole[n + 1 + q, 1]
                    top, bottom = padded[3, i, j:j + width + 1], padded[3, i + 1, j:j + width + 1]
                    fr, fc = frac[n + 1 + q, 0], frac[n + 1 + q, 1]
                    for col in range(width):
                        reads[q, col] = _bilinear(top, bottom, col, fr, fc)
                for col in range(width):
                    fl, fr_, rl, rr = reads[0, col], reads[1, col], reads[2, col], reads[3, col]
                    acc[col] += (w[7] * (max(abs(fl - rr), abs(fr_ - rl)) / diagonal)
                                 + w[8] * (abs(fl - fr_ - rl + rr) / diagonal))
            if not least:
                target = out[k, row]
                for col in range(width):
                    target[col] = acc[col]
            elif k == 0:
                for col in range(width):
                    best[0, col] = acc[col]
            else:
                target, last = best[k % 2], best[1 - k % 2]
                for col in range(width):
                    value = acc[col]
                    target[col] = value if value < last[col] else last[col]
        if least:
            target, last = out[0, row], best[(count - 1) % 2]
            for col in range(width):
                target[col] = last[col]
