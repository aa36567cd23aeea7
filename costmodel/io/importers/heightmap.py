"""Heightmap images (PNG) to Terrex maps."""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np

from costmodel.core.budget import check_map_cells
from costmodel.core.errors import FormatError, MapError
from costmodel.core.terrain_map import ELEVATION, TerrainMap

_FULL_SCALE = {np.dtype(np.uint8): 255.0, np.dtype("<u2"): 65535.0, np.dtype(">u2"): 65535.0}
# Pillow modes of 8-bit grey, grey+alpha, colour, colour+alpha and 16-bit grey PNGs
_MODES = ("L", "LA", "RGB", "RGBA", "I;16", "I;16B", "I;16L")


def read_heightmap_image(path: str | os.PathLike) -> np.ndarray:
    """Grey values in 0-1 of a PNG heightmap, float64 ``[H, W]`` in image order (row 0 = top).

    8-bit images are divided by 255, 16-bit ones by 65535. An alpha channel is ignored (a
    grey+alpha image keeps the height in its first channel); colour and palette images are
    turned grey with scikit-image's ``rgb2gray`` (ITU-R BT.709 luma). Only PNG is decoded
    (Pillow, restricted to its PNG plugin: uploads are untrusted). The size in the image
    header is checked against the cell budget before any pixel is decoded (Pillow's own
    decompression-bomb limit, ``Image.MAX_IMAGE_PIXELS``, applies too).
    """
    from PIL import Image, UnidentifiedImageError
    from skimage.color import rgb2gray

    path = Path(path)
    if not path.is_file():
        raise FormatError(f"{path}: no such file")
    try:
        with Image.open(path, formats=["PNG"]) as image:
            width, height = image.size
            check_map_cells(height, width, f"{path}: PNG of {width} x {height} pixels")
            if image.mode in ("P", "PA"):
                image = image.convert("RGBA")
            elif image.mode == "1":
                image = image.convert("L")
            mode = image.mode
            pixels = np.asarray(image)
    except (UnidentifiedImageError, Image.DecompressionBombError) as exc:
        raise FormatError(f"{path}: not a readable PNG image ({exc})") from None
    except (OSError, SyntaxError, ValueError) as exc:  # truncated or corrupt data
        raise FormatError(f"{path}: not a readable PNG image ({type(exc).__name__}: {exc})") from None
    full_scale = _FULL_SCALE.get(pixels.dtype)
    if full_scale is None or mode not in _MODES:
        raise FormatError(f"{path}: unsupported PNG pixel format {mode} (8-bit or 16-bit grey or colour only)")
    grey = pixels.astype(np.float64) / full_scale
    if grey.ndim == 3 and grey.shape[2] in (3, 4):
        return rgb2gray(grey[..., :3])
    return grey[..., 0] if grey.ndim == 3 else grey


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
