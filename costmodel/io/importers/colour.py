"""Colour conversions shared by the importers: packed PCL/grid_map RGB and Lab ``a``, ``b``.

Terrex keeps only the ``a`` and ``b`` channels of CIE Lab (SPEC §1: ``L`` follows the
lighting, not the terrain).
"""

from __future__ import annotations

import numpy as np
from skimage.color import rgb2lab


def unpack_rgb(packed: np.ndarray) -> np.ndarray:
    """``[N, 3]`` float64 RGB in 0-1 from PCL-style packed colour.

    ``packed`` holds ``0x00RRGGBB`` (or ``0xAARRGGBB``; alpha is dropped) either as uint32 or
    as the bits of a float32 (PCL's ``rgb`` field, grid_map's ``color`` layer).
    """
    packed = np.asarray(packed)
    if packed.dtype.kind == "f":
        bits = packed.astype(np.float32).view(np.uint32)
    else:
        bits = packed.astype(np.uint32)
    channels = np.stack([(bits >> 16) & 0xFF, (bits >> 8) & 0xFF, bits & 0xFF], axis=-1)
    return channels.astype(np.float64) / 255.0


def lab_ab(rgb: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Lab ``a`` and ``b`` (scikit-image ``rgb2lab``, D65) of RGB values in 0-1, shape ``[..., 3]``.

    Non-finite RGB gives NaN.
    """
    rgb = np.asarray(rgb, dtype=np.float64)
    known = np.isfinite(rgb).all(axis=-1)
    lab = rgb2lab(np.clip(np.where(known[..., None], rgb, 0.0), 0.0, 1.0).reshape(-1, 1, 3))
    lab = lab.reshape(rgb.shape)
    a = np.where(known, lab[..., 1], np.nan)
    b = np.where(known, lab[..., 2], np.nan)
    return a, b
