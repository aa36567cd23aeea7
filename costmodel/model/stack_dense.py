"""A stacked heading-aware classifier's logits for every cell and heading bin in one pass
(``costmodel.model.stacked``; the kernel: ``costmodel.model.stack_kernels.stack_band``): the
network's coefficient map, the features' map-frame fields and the stack's weights in, the logit
``a · clip(z) + w · f + b`` of each bin (or only the least over the bins) out, in bands of map rows
spread over torch's threads as single-threaded tasks (``costmodel.model.torch_threads.map_single_threaded``)."""

from __future__ import annotations

import numpy as np
import torch

from costmodel.model.torch_threads import map_single_threaded
from costmodel.model.heading_features import FEATURES, FeatureFields
from costmodel.model.linear_head import LinearHead
from costmodel.model.stack_kernels import stack_band

ROUGHNESS_FIELD = 2   # of FeatureFields.padded: g_x, g_y, roughness, level, strip


def stack_fields(linear: LinearHead, terrain) -> FeatureFields:
    """The features' map-frame fields of ``terrain`` for ``linear``'s footprint, in bands over
    torch's threads: once per costmap, shared by every member of an ensemble."""
    return linear.fields(terrain, map_bands=map_single_threaded, bands=torch.get_num_threads())


def roughness_linear(fields: FeatureFields, linear: LinearHead) -> np.ndarray:
    """The linear part ``w · f + b`` of a heading-free stack (weight on roughness alone, the one
    heading-free feature) at every cell, float32 ``[1, H, W]``: the roughness field itself, with
    no read at any heading (``heading_features``' arithmetic: the feature is the field's value)."""
    margin = fields.margin
    roughness = fields.padded[ROUGHNESS_FIELD, margin:-margin, margin:-margin].astype(np.float64)
    return (roughness * linear.weights[FEATURES.index("roughness")] + linear.intercept).astype(np.float32)[None]


def stack_logits(fields: FeatureFields, linear: LinearHead, score_weight: float, coefficients: np.ndarray,
                 basis: np.ndarray, headings: np.ndarray, score_range: tuple[float, float], *,
                 least: bool) -> np.ndarray:
    """The stack's logit of every cell at each of ``headings`` (radians; ``basis`` ``[K, J]`` their
    Fourier basis) from one network's ``coefficients`` (float32 ``[J, H, W]``, NaN where not
    scored), its score clipped to ``score_range``: float32 ``[K, H, W]``, or with ``least`` the
    least over the bins ``[1, H, W]``."""
    height, width = coefficients.shape[1:]
    headings = np.asarray(headings, dtype=np.float64).reshape(-1)
    out = np.empty((1 if least else headings.size, height, width), dtype=np.float32)
    step = max(1, -(-height // (4 * torch.get_num_threads())))
    cos, sin = np.cos(headings), np.sin(headings)
    weights = np.asarray(linear.weights, dtype=np.float64)
    table = np.ascontiguousarray(basis, dtype=np.float32)

    def band(start: int) -> None:
        stop = min(height, start + step)
        stack_band(fields.padded, fields.margin, start, cos, sin, fields.ahead, fields.middle, fields.corners, weights,
                   float(linear.intercept), float(score_weight), coefficients, table, float(score_range[0]),
                   float(score_range[1]), least, out[:, start:stop])

    map_single_threaded(band, list(range(0, height, step)))
    return out
