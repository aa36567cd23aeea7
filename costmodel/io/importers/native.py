"""Terrex's native JSON map (SPEC §3, docs/formats.md): ``{resolution, origin, frame, layers}``.

Row 0 of every layer is the bottom row (lowest y), x grows along a row, ``null`` is unknown.
A layer is nested rows of numbers or null, or a base64 object ``{dtype, shape, base64}``
(little-endian ``float32``/``float64``, row 0 first). The service reads the same maps from
request bodies (app/service/map_payloads.py) and the CLI from files (``import_map``).

Nothing of a layer's size is allocated before its declared size passed the cell budget
(``costmodel.core.budget``): a base64 layer's ``shape``, nested rows' row count × first row's length.
"""

from __future__ import annotations

import base64
import binascii
import math
from collections.abc import Mapping
from typing import Any

import numpy as np

from costmodel.core.budget import check_map_cells
from costmodel.core.errors import FormatError, MapError
from costmodel.core.terrain_map import TerrainMap

DTYPES = {"float32": "<f4", "float64": "<f8"}
KEYS = ("resolution", "origin", "frame", "layers")
MAX_LAYERS = 32
MAX_SIDE = 65536


def is_native_map(payload: Any) -> bool:
    """Whether a decoded JSON value looks like a native map: an object with ``resolution`` and
    ``layers`` (:func:`native_map_from_json` checks the rest)."""
    return isinstance(payload, Mapping) and "resolution" in payload and "layers" in payload


def native_map_from_json(payload: Any) -> TerrainMap:
    """A TerrainMap from a decoded native JSON map; :class:`FormatError` naming the field that
    is missing or malformed."""
    if not isinstance(payload, Mapping):
        raise FormatError("a Terrex JSON map must be an object {resolution, origin, frame, layers}")
    unknown = sorted(set(payload) - set(KEYS))
    if unknown:
        raise FormatError(f"not a valid Terrex map: unknown field {unknown[0]!r} (fields: {', '.join(KEYS)})")
    if "resolution" not in payload or "layers" not in payload:
        raise FormatError("not a valid Terrex map: resolution and layers are required")
    origin = payload.get("origin", (0.0, 0.0))
    if not isinstance(origin, (list, tuple)) or len(origin) != 2:
        raise FormatError("not a valid Terrex map: origin must be [x, y] in metres")
    layers = payload["layers"]
    if not isinstance(layers, Mapping) or not 1 <= len(layers) <= MAX_LAYERS:
        raise FormatError(f"not a valid Terrex map: layers must be an object of 1 to {MAX_LAYERS} named layers")
    frame = payload.get("frame", "map")
    for name, value in (("resolution", payload["resolution"]), ("origin", origin[0]), ("origin", origin[1])):
        if isinstance(value, bool) or not isinstance(value, (int, float)):
            raise FormatError(f"not a valid Terrex map: {name} must be numbers, got {value!r}")
    if not isinstance(frame, str):
        raise FormatError(f"not a valid Terrex map: frame must be a string, got {frame!r}")
    return native_map(layers, payload["resolution"], (origin[0], origin[1]), frame)


def native_map(layers: Mapping[str, Any], resolution: float, origin: tuple[float, float] = (0.0, 0.0),
               frame: str = "map") -> TerrainMap:
    """A TerrainMap from native layers (``name → nested rows`` or ``name → {dtype, shape,
    base64}``, a mapping or an object with those attributes) and the map's geometry (metres)."""
    arrays = {}
    for name, value in layers.items():
        if not isinstance(name, str):
            raise FormatError(f"layer names must be strings, got {name!r}")
        arrays[name] = _layer(name, value)
    try:
        terrain = TerrainMap(arrays, resolution, origin[0], origin[1], frame)
    except MapError as exc:
        raise FormatError(str(exc)) from None
    if all(np.isnan(v).all() for v in terrain.layers.values()):
        raise FormatError("every cell of every layer is unknown (null)")
    return terrain


def _layer(name: str, value: Any) -> np.ndarray:
    array = _nested_layer(name, value) if isinstance(value, list) else _base64_layer(name, value)
    with np.errstate(over="ignore"):  # beyond float32's range is refused just below
        array = array.astype(np.float32)
    if np.isinf(array).any():  # after the cast: 1e39 is finite in float64, not in float32
        raise FormatError(f"layer {name!r}: infinite values or values beyond float32's range "
                          "(use null for unknown cells)")
    return array


def _field(value: Any, key: str, default: Any = None) -> Any:
    return value.get(key, default) if isinstance(value, Mapping) else getattr(value, key, default)


def _base64_layer(name: str, value: Any) -> np.ndarray:
    dtype_name, shape, text = _field(value, "dtype", "float32"), _field(value, "shape"), _field(value, "base64")
    if (not isinstance(dtype_name, str) or dtype_name not in DTYPES or not isinstance(text, str) or not isinstance(shape, (list, tuple))
            or len(shape) != 2 or not all(type(side) is int and 1 <= side <= MAX_SIDE for side in shape)):
        raise FormatError(f"layer {name!r}: a layer is an array of rows (arrays of numbers or null) or a base64 "
                          f"object {{dtype: float32|float64, shape: [H, W] (1 to {MAX_SIDE}), base64}}")
    height, width = shape
    check_map_cells(height, width, f"layer {name!r}")
    dtype = np.dtype(DTYPES[dtype_name])
    expected = height * width * dtype.itemsize
    if len(text) != 4 * math.ceil(expected / 3):
        raise FormatError(f"layer {name!r}: {len(text)} base64 characters cannot hold shape "
                          f"{list(shape)} of {dtype_name} ({expected} bytes)")
    try:
        raw = base64.b64decode(text, validate=True)
    except (binascii.Error, ValueError):
        raise FormatError(f"layer {name!r}: base64 is not valid") from None
    if len(raw) != expected:
        raise FormatError(f"layer {name!r}: {len(raw)} bytes do not make shape {list(shape)} of {dtype_name}")
    return np.frombuffer(raw, dtype=dtype).reshape(height, width)


def _nested_layer(name: str, rows: list) -> np.ndarray:
    if not rows or not isinstance(rows[0], list) or not rows[0]:
        raise FormatError(f"layer {name!r}: rows must be non-empty lists of equal length")
    height, width = len(rows), len(rows[0])
    check_map_cells(height, width, f"layer {name!r}")  # declared: row count x first row's length
    if not all(isinstance(row, list) and len(row) == width for row in rows):
        raise FormatError(f"layer {name!r}: rows must be non-empty lists of equal length")
    try:
        return np.array(rows, dtype=np.float64)  # null becomes NaN
    except (TypeError, ValueError, OverflowError):
        raise FormatError(f"layer {name!r}: values must be numbers or null") from None
