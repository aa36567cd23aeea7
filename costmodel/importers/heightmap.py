"""Heightmap images (PNG) to Terrex maps."""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np

from costmodel.errors import FormatError, MapError
from costmodel.terrain_map import ELEVATION, TerrainMap

_FULL_SCALE = {np.dtype(np.uint8): 255.0, np.dtype(np.uint16): 65535.0}


def read_heightmap_image(path: str | os.PathLike) -> np.ndarray:
    """Grey values in 0-1 of a heightmap image, float64 ``[H, W]`` in image order (row 0 = top).

    8-bit images are divided by 255, 16-bit ones by 65535. An alpha channel is ignored (a
    grey+alpha image keeps the height in its first channel); colour images are turned grey
    with scikit-image's ``rgb2gray`` (ITU-R BT.709 luma).
    """
    from skimage.color import rgb2gray
    from skimage.io import imread

    path = Path(path)
    if not path.is_file():
        raise FormatError(f"{path}: no such file")
    try:
        image = imread(path)
    except (OSError, ValueError, SyntaxError) as exc:
        raise FormatError(f"{path}: not a readable image ({exc})") from None
    full_scale = _FULL_SCALE.get(image.dtype)
    if full_scale is None:
        raise FormatError(f"{path}: unsupported pixel type {image.dtype} (8-bit or 16-bit images only)")
    if image.ndim == 3 and image.shape[2] in (3, 4):
        return rgb2gray(image[..., :3].astype(np.float64) / full_scale)
    if image.ndim == 3 and image.shape[2] == 2:
        image = image[..., 0]
    if image.ndim != 2:
        raise FormatError(f"{path}: expected a grey or colour image, got an array of shape {image.shape}")
    return image.astype(np.float64) / full_scale


def heightmap_from_png(path: str | os.PathLike, resolution: float, height_scale: float = 1.0, *,
                       origin: tuple[float, float] = (0.0, 0.0), frame: str = "map") -> TerrainMap:
    """A map whose ``elevation`` (m) is grey value (0-1) × ``height_scale``; one pixel per cell.

    The image's top row is the map's highest-y row (a map seen from above, x to the right,
    y up), so Terrex's row 0 (lowest y) is the image's bottom row. ``origin`` is the
    lower-left corner in metres.
    """
    if not (np.isfinite(resolution) and resolution > 0):
        raise MapError(f"a heightmap needs a positive resolution in metres per pixel, got {resolution}")
    if not np.isfinite(height_scale):
        raise MapError(f"height scale must be a finite number of metres, got {height_scale}")
    grey = read_heightmap_image(path)
    elevation = np.flipud(grey * height_scale).astype(np.float32)
    return TerrainMap({ELEVATION: elevation}, resolution, origin[0], origin[1], frame)
