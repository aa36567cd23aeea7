"""The numba kernels of the heading-aware features (``costmodel.model.heading_features``): the
map-frame fields of a band of rows, and the features / linear part of (cell, heading) for a pose
and for a whole band of a ``[K, H, W]`` costmap, with one arithmetic for both paths.

Each kernel works on a band of map rows, without the GIL, so callers can spread bands over
threads. Loops run over a map row's columns innermost with every offset fixed for the row (the
reads of one heading are the same shifted bilinear read for every cell), so LLVM vectorises them.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

FIELD_COUNT = 5   # g_x, g_y, roughness, level, strip (costmodel.model.heading_features.FeatureFields)


@njit(cache=True, nogil=True)
def fields_band(z, n_f, n_w, ramp, start, stop, margin, padded):
    """Rows ``start … stop − 1`` of the fields of the (filled, centred) elevation ``z`` ``[H, W]``
    (float64) into the interior of ``padded`` ``[5, H + 2m, W + 2m]`` (float32; margins left as they
    are): box sums over ``n_f`` (and ``n_w``) cells, rows and columns beyond the map clamped to its
    edge (``mode="nearest"``); ``ramp`` the box's ``n_f`` offsets in metres (the plane fit's x and y)."""
    height, width = z.shape
    half_f, half_w = n_f // 2, n_w // 2
    reach = max(half_f, half_w)
    norm = float(np.sum(ramp * ramp))
    spread = norm / n_f
    # column sums of one output row (clamped rows): z, y·z, z² over n_f rows and z over n_w rows,
    # edge-extended by the half box for the row pass
    columns = np.empty((3, width + 2 * half_f))
    strip_columns = np.empty(width + 2 * half_w)
    sums = np.empty((5, width))   # Σ z, Σ x·z, Σ y·z, Σ z² over the box; Σ z over the strip's box
    for r in range(start, stop):
        columns[:] = 0.0
        strip_columns[:] = 0.0
        for i in range(-reach, reach + 1):
            source = z[min(max(r + i, 0), height - 1)]
            if abs(i) <= half_f:
                weight = ramp[i + half_f]
                for c in range(width):
                    value = source[c]
                    columns[0, half_f + c] += value
                    columns[1, half_f + c] += weight * value
                    columns[2, half_f + c] += value * value
            if abs(i) <= half_w:
                for c in range(width):
                    strip_columns[half_w + c] += source[c]
        for q in range(3):
            columns[q, :half_f] = columns[q, half_f]
            columns[q, half_f + width:] = columns[q, half_f + width - 1]
        strip_columns[:half_w] = strip_columns[half_w]
        strip_columns[half_w + width:] = strip_columns[half_w + width - 1]
        sums[:] = 0.0
        for j in range(n_f):
            weight = ramp[j]
            for c in range(width):
                sums[0, c] += columns[0, c + j]
                sums[1, c] += weight * columns[0, c + j]     # the ramp along the columns
                sums[2, c] += columns[1, c + j]              # the ramp along the rows
                sums[3, c] += columns[2, c + j]
        for j in range(n_w):
            for c in range(width):
                sums[4, c] += strip_columns[c + j]
        row = margin + r
        for c in range(width):
            # the box's coordinates are centred and orthogonal, so the plane's three fits separate
            mean = sums[0, c] / (n_f * n_f)
            gx = sums[1, c] / (n_f * norm)
            gy = sums[2, c] / (n_f * norm)
            variance = sums[3, c] / (n_f * n_f) - mean * mean - (gx * gx + gy * gy) * spread
            padded[0, row, margin + c] = gx
            padded[1, row, margin + c] = gy
            padded[2, row, margin + c] = math.sqrt(max(variance, 0.0))
            padded[3, row, margin + c] = mean
            padded[4, row, margin + c] = sums[4, c] / (n_w * n_w)


# One read rule for both paths: a point at integer cell (r, c) plus an offset (dr, dc) cells is read
# from the edge-padded field at r + floor(dr), c + floor(dc) with fractions dr − floor(dr),
# dc − floor(dc) (edge padding + bilinear = clamping the point to the map, exactly), so a pose and
# a costmap's cell at the same heading do the same arithmetic.

@njit(cache=True, nogil=True)
def _split(offset: float) -> tuple[int, float]:
    whole = math.floor(offset)
    return int(whole), offset - whole


@njit(cache=True, nogil=True)
def plan(cos, sin, ahead, middle, corners):
    """The reads at heading ``(cos, sin)``: whole ``[n + 5, 2]`` and fractional row and column
    offsets — the strip at the ``n`` points ahead, the middle point (g_x, g_y, roughness), the
    level at the corners FL, FR, RL, RR."""
    a, b = corners[0], corners[1]
    n = ahead.size
    offsets = np.empty((n + 5, 2))
    for p in range(n):
        offsets[p, 0], offsets[p, 1] = ahead[p] * sin, ahead[p] * cos
    offsets[n, 0], offsets[n, 1] = middle * sin, middle * cos
    signs = ((1.0, 1.0), (1.0, -1.0), (-1.0, 1.0), (-1.0, -1.0))
    for q in range(4):
        along, left = signs[q][0] * a, signs[q][1] * b
        offsets[n + 1 + q, 0], offsets[n + 1 + q, 1] = along * sin + left * cos, along * cos - left * sin
    whole = np.empty((n + 5, 2), dtype=np.int64)
    frac = np.empty((n + 5, 2), dtype=np.float32)
    for p in range(n + 5):
        for axis in range(2):
            whole[p, axis], frac[p, axis] = _split(offsets[p, axis])
    return whole, frac


@njit(cache=True, nogil=True, inline="always")
def _bilinear(top, bottom, col, fr, fc):
    """Between ``top[col]``, ``top[col + 1]`` and the ``bottom`` row's pair (float32)."""
    upper = top[col] + fc * (top[col + 1] - top[col])
    lower = bottom[col] + fc * (bottom[col + 1] - bottom[col])
    return upper + fr * (lower - upper)


@njit(cache=True, nogil=True, inline="always")
def _features(gx, gy, roughness, level, up, down, mid_gx, mid_gy, mid_roughness, fl, fr, rl, rr, cos, sin,
              diagonal):
    """The nine features (``FEATURES``' order) of one (cell, heading) from its fields and reads."""
    return (abs(gx * cos + gy * sin), abs(-gx * sin + gy * cos), roughness, up - level, level - down,
            abs(mid_gx * cos + mid_gy * sin), mid_roughness,
            max(abs(fl - rr), abs(fr - rl)) / diagonal, abs(fl - fr - rl + rr) / diagonal)


# Running extremes are kept in pairs of buffers, each step reading one and writing the other: a
# select written back where it was read becomes a masked store, which is slow on some CPUs (AMD's).

@njit(cache=True, nogil=True, inline="always")
def _strip_extremes(padded, r, c0, width, n, whole, frac, scratch):
    """The strip's highest and lowest read ahead of cells ``(r, c0 … c0 + width − 1)``, into two of
    the rows of ``scratch`` ``[4, ≥ width]``: returns their indices (highest, lowest)."""
    for p in range(n):
        i, j = r + whole[p, 0], c0 + whole[p, 1]
        top, bottom = padded[4, i, j:j + width + 1], padded[4, i + 1, j:j + width + 1]
        fr, fc = frac[p, 0], frac[p, 1]
        up, down = scratch[p % 2], scratch[2 + p % 2]
        if p == 0:
            for col in range(width):
                up[col] = _bilinear(top, bottom, col, fr, fc)
                down[col] = up[col]
        else:
            last_up, last_down = scratch[1 - p % 2], scratch[3 - p % 2]
            for col in range(width):
                value = _bilinear(top, bottom, col, fr, fc)
                high, low = last_up[col], last_down[col]
                up[col] = value if value > high else high
                down[col] = value if value < low else low
    return (n - 1) % 2, 2 + (n - 1) % 2


@njit(cache=True, nogil=True)
def pose_features(padded, margin, rows, cols, cos, sin, ahead, middle, corners, out):
    """The features ``out`` ``[N, 9]`` of cells ``(rows[m], cols[m])`` at headings ``(cos[m], sin[m])``."""
    n = ahead.size
    scratch = np.empty((4, 1), dtype=np.float32)
    reads = np.empty(7, dtype=np.float32)
    diagonal = np.float32(corners[2])
    for m in range(rows.size):
        whole, frac = plan(cos[m], sin[m], ahead, middle, corners)
        r, c = rows[m] + margin, cols[m] + margin
        high, low = _strip_extremes(padded, r, c, 1, n, whole, frac, scratch)
        for q in range(7):
            field, point = (q, n) if q < 3 else (3, n + q - 2)   # the middle point's g_x, g_y, roughness; corners
            i, j = r + whole[point, 0], c + whole[point, 1]
            reads[q] = _bilinear(padded[field, i], padded[field, i + 1], j, frac[point, 0], frac[point, 1])
        values = _features(padded[0, r, c], padded[1, r, c], padded[2, r, c], padded[3, r, c], scratch[high, 0],
                           scratch[low, 0], reads[0], reads[1], reads[2], reads[3], reads[4], reads[5], reads[6],
                           np.float32(cos[m]), np.float32(sin[m]), diagonal)
        for f in range(9):
            out[m, f] = values[f]


@njit(cache=True, nogil=True)
def dense_band(padded, margin, row0, cos, sin, ahead, middle, corners, weights, intercept, offset, least, out):
    """Rows ``row0 …`` of the map: ``float32(w · f + b) + offset`` per bin into ``out[k]``, or with
    ``least`` the least over the bins into ``out[0]`` (strictly less: ties to the lower bin); the
    features of each cell summed as they are made, never stored; a map row at a time, every bin."""
    count, rows, width = cos.size, out.shape[1], out.shape[2]
    n = ahead.size
    scratch = np.empty((4, width), dtype=np.float32)
    best = np.empty((2, width), dtype=np.float32)      # the least so far, in turns (as the strip's extremes)
    diagonal = np.float32(corners[2])
    plans = [plan(cos[k], sin[k], ahead, middle, corners) for k in range(count)]
    w0, w1, w2, w3, w4, w5, w6, w7, w8 = (weights[0], weights[1], weights[2], weights[3], weights[4], weights[5],
                                          weights[6], weights[7], weights[8])
    for row in range(rows):
        r = row0 + row + margin
        shift = offset[row0 + row]
        gx, gy = padded[0, r, margin:margin + width], padded[1, r, margin:margin + width]
        roughness, level = padded[2, r, margin:margin + width], padded[3, r, margin:margin + width]
        for k in range(count):
            whole, frac = plans[k]
            kcos, ksin = np.float32(cos[k]), np.float32(sin[k])
            high, low = _strip_extremes(padded, r, margin, width, n, whole, frac, scratch)
            up, down = scratch[high], scratch[low]
            i, j = r + whole[n, 0], margin + whole[n, 1]
            mfr, mfc = frac[n, 0], frac[n, 1]
            g0, g1 = padded[0, i, j:j + width + 1], padded[0, i + 1, j:j + width + 1]
            h0, h1 = padded[1, i, j:j + width + 1], padded[1, i + 1, j:j + width + 1]
            s0, s1 = padded[2, i, j:j + width + 1], padded[2, i + 1, j:j + width + 1]
            i, j = r + whole[n + 1, 0], margin + whole[n + 1, 1]
            a0, a1, afr, afc = padded[3, i, j:j + width + 1], padded[3, i + 1, j:j + width + 1], frac[n + 1, 0], frac[n + 1, 1]
            i, j = r + whole[n + 2, 0], margin + whole[n + 2, 1]
            b0, b1, bfr, bfc = padded[3, i, j:j + width + 1], padded[3, i + 1, j:j + width + 1], frac[n + 2, 0], frac[n + 2, 1]
            i, j = r + whole[n + 3, 0], margin + whole[n + 3, 1]
            c0, c1, cfr, cfc = padded[3, i, j:j + width + 1], padded[3, i + 1, j:j + width + 1], frac[n + 3, 0], frac[n + 3, 1]
            i, j = r + whole[n + 4, 0], margin + whole[n + 4, 1]
            d0, d1, dfr, dfc = padded[3, i, j:j + width + 1], padded[3, i + 1, j:j + width + 1], frac[n + 4, 0], frac[n + 4, 1]
            target, last = (best[k % 2], best[1 - k % 2]) if least else (out[k, row], out[k, row])
            first = not least or k == 0
            for col in range(width):
                f = _features(gx[col], gy[col], roughness[col], level[col], up[col], down[col],
                              _bilinear(g0, g1, col, mfr, mfc), _bilinear(h0, h1, col, mfr, mfc),
                              _bilinear(s0, s1, col, mfr, mfc), _bilinear(a0, a1, col, afr, afc),
                              _bilinear(b0, b1, col, bfr, bfc), _bilinear(c0, c1, col, cfr, cfc),
                              _bilinear(d0, d1, col, dfr, dfc), kcos, ksin, diagonal)
                total = (intercept + w0 * f[0] + w1 * f[1] + w2 * f[2] + w3 * f[3] + w4 * f[4] + w5 * f[5]
                         + w6 * f[6] + w7 * f[7] + w8 * f[8])
                value = np.float32(total) + shift[col]
                target[col] = value if first or value < last[col] else last[col]
        if least:
            out[0, row] = best[(count - 1) % 2]
