"""Heightmap images (PNG) to Terrex maps.

An image is read as declared or not at all: its IHDR header is checked against the cell budget
before a pixel is decoded, and its compressed data must inflate to exactly what the header
declares (:func:`check_png_data`; Pillow fills the rows of an image data stream that ends early
with zeros: a 92-byte PNG declaring 4096² became a map of 16.7 M zero heights). Pixels are
turned into heights in strips of rows, so that reading one holds the decoded pixels, the
output and one strip: a small multiple of the decoded size.
"""

from __future__ import annotations

import math
import os
import struct
import zlib
from pathlib import Path

import numpy as np

from costmodel.core.budget import check_map_cells
from costmodel.core.errors import FormatError, MapError
from costmodel.core.terrain_map import ELEVATION, TerrainMap

_FULL_SCALE = {np.dtype(np.uint8): 255.0, np.dtype("<u2"): 65535.0, np.dtype(">u2"): 65535.0}
# Pillow modes of 8-bit grey, grey+alpha, colour, colour+alpha and 16-bit grey PNGs
_MODES = ("L", "LA", "RGB", "RGBA", "I;16", "I;16B", "I;16L")
# PNG colour type -> samples per pixel (grey, RGB, palette, grey+alpha, RGBA)
_SAMPLES = {0: 1, 2: 3, 3: 1, 4: 2, 6: 4}
# Adam7 passes: (first column, first row, column step, row step)
_ADAM7 = ((0, 0, 8, 8), (4, 0, 8, 8), (0, 4, 4, 8), (2, 0, 4, 4), (0, 2, 2, 4), (1, 0, 2, 2), (0, 1, 1, 2))
_PIECE = 1 << 20      # bytes inflated at a time while counting
STRIP_ROWS = 64       # image rows turned into heights at a time


def _declared_data_bytes(width: int, height: int, depth: int, colour: int, interlace: int) -> int:
    """Bytes the image data inflate to: each row of each (Adam7) pass is a filter byte and its
    packed samples."""
    bits = depth * _SAMPLES[colour]
    passes = _ADAM7 if interlace else ((0, 0, 1, 1),)
    total = 0
    for col0, row0, dcol, drow in passes:
        cols, rows = math.ceil(max(width - col0, 0) / dcol), math.ceil(max(height - row0, 0) / drow)
        if cols and rows:
            total += rows * (1 + math.ceil(cols * bits / 8))
    return total


def check_png_data(path: str | os.PathLike) -> None:
    """Refuse (FormatError) a PNG whose image data (its IDAT chunks, inflated) hold fewer or more
    bytes than its IHDR header declares, or whose data stream does not end: a truncated or
    padded image. Reads and inflates piece by piece, keeping nothing."""
    with open(path, "rb") as handle:
        head = handle.read(33)
        if len(head) < 33 or head[12:16] != b"IHDR":
            raise FormatError(f"{path}: not a PNG image (no IHDR header)")
        width, height, depth, colour, _, _, interlace = struct.unpack(">IIBBBBB", head[16:29])
        if colour not in _SAMPLES or depth not in (1, 2, 4, 8, 16):
            raise FormatError(f"{path}: PNG header declares colour type {colour} with bit depth {depth}")
        expected = _declared_data_bytes(width, height, depth, colour, interlace)
        inflater, found = zlib.decompressobj(), 0
        while not inflater.eof and len(chunk := handle.read(8)) == 8:
            length, kind = struct.unpack(">I4s", chunk)
            if kind == b"IEND":
                break
            if kind != b"IDAT":
                handle.seek(length + 4, os.SEEK_CUR)
                continue
            left = length
            while left and not inflater.eof and (piece := handle.read(min(left, _PIECE))):
                left -= len(piece)
                while piece and not inflater.eof:
                    try:
                        found += len(inflater.decompress(piece, _PIECE))
                    except zlib.error as exc:
                        raise FormatError(f"{path}: corrupt PNG image data ({exc})") from None
                    if found > expected:
                        raise FormatError(f"{path}: PNG image data inflate beyond the {expected} bytes its "
                                          f"header declares ({width} x {height} pixels)")
                    piece = inflater.unconsumed_tail
            handle.seek(left + 4, os.SEEK_CUR)  # what is left of the chunk, and its CRC
    if not inflater.eof or found != expected:
        raise FormatError(f"{path}: truncated PNG: its image data hold {found} of the {expected} bytes its header "
                          f"declares ({width} x {height} pixels)")


def read_heightmap_image(path: str | os.PathLike, scale: float = 1.0, *, dtype: type = np.float64,
                         bottom_up: bool = False) -> np.ndarray:
    """Grey values in 0-1 of a PNG heightmap times ``scale``, ``[H, W]`` of ``dtype``, in image
    order (row 0 = top), or with ``bottom_up`` in map order (row 0 = the image's bottom row).

    8-bit images are divided by 255, 16-bit ones by 65535. An alpha channel is ignored (a
    grey+alpha image keeps the height in its first channel); colour and palette images are
    turned grey with scikit-image's ``rgb2gray`` (ITU-R BT.709 luma). Only PNG is decoded
    (Pillow, restricted to its PNG plugin: uploads are untrusted). The size in the image
    header is checked against the cell budget before any pixel is decoded (Pillow's own
    decompression-bomb limit, ``Image.MAX_IMAGE_PIXELS``, applies too), and the image data
    must hold what the header declares (:func:`check_png_data`).
    """
    from PIL import Image, UnidentifiedImageError

    path = Path(path)
    if not path.is_file():
        raise FormatError(f"{path}: no such file")
    try:
        with Image.open(path, formats=["PNG"]) as image:
            width, height = image.size
            check_map_cells(height, width, f"{path}: PNG of {width} x {height} pixels")
            check_png_data(path)
            if image.mode in ("P", "PA"):
                image = image.convert("RGBA")
            elif image.mode == "1":
                image = image.convert("L")
            image.load()
            mode = image.mode
            if mode not in _MODES:
                raise FormatError(f"{path}: unsupported PNG pixel format {mode} (8-bit or 16-bit grey or colour only)")
            out = np.empty((height, width), dtype=dtype)
            target = out[::-1] if bottom_up else out
            for start in range(0, height, STRIP_ROWS):  # the decoded image, then one strip at a time
                pixels = np.asarray(image.crop((0, start, width, min(start + STRIP_ROWS, height))))
                target[start:start + STRIP_ROWS] = _grey(pixels, _FULL_SCALE[pixels.dtype]) * scale
    except (UnidentifiedImageError, Image.DecompressionBombError) as exc:
        raise FormatError(f"{path}: not a readable PNG image ({exc})") from None
    except (OSError, SyntaxError, ValueError) as exc:  # truncated or corrupt data
        raise FormatError(f"{path}: not a readable PNG image ({type(exc).__name__}: {exc})") from None
    return out


def _grey(pixels: np.ndarray, full_scale: float) -> np.ndarray:
    """Grey values in 0-1 (float64) of a strip of pixel rows ``[rows, W]`` or ``[rows, W, C]``."""
    from skimage.color import rgb2gray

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
    elevation = read_heightmap_image(path, height_scale, dtype=np.float32, bottom_up=True)
    return TerrainMap({ELEVATION: elevation}, resolution, origin[0], origin[1], frame)
