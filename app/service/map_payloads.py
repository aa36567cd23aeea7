"""Maps from request payloads: Terrex native JSON, grid_map JSON (rosbridge), uploaded files.

Nothing of a map's size is allocated before its declared size passed the cell budget
(``costmodel.budget``): a base64 layer's ``shape``, nested rows' row count × first row's
length. A JSON body's parse is bounded too: before it is parsed (as it streams in, for the
map routes' JSON bodies: app/service/limits.py) its count of JSON values is bounded by
:func:`json_values_bound`, since each parsed value costs ~30 bytes of Python objects.
"""

from __future__ import annotations

import base64
import binascii
import json
import math
from pathlib import Path
from typing import Any

import numpy as np
from pydantic import ValidationError

from app.files import check_hdf5
from app.service.schemas import Base64Layer, MapIn
from costmodel import TerrainMap, read_map
from costmodel.budget import BudgetError, check_map_cells, max_cells
from costmodel.errors import FormatError, MapError

DTYPES = {"float32": "<f4", "float64": "<f8"}
# Uploads whose suffix names a format of the map importers (costmodel.importers.import_map).
IMPORTER_SUFFIXES = (".json", ".pcd", ".npy", ".png", ".bag")
# A JSON map body may hold at most this share of the cell budget as JSON values: nested rows
# of up to 2048² cells at the default budget of 4096² (larger maps: base64 layers or HDF5).
JSON_VALUES_SHARE = 4


def json_values_bound() -> int:
    """The most JSON values (numbers, nulls, strings, ...) a map body may hold."""
    return max_cells() // JSON_VALUES_SHARE


def json_values_in(data: bytes) -> int:
    """An upper bound of the JSON values in (a piece of) a JSON text: every value but the
    first of an array or object follows a comma, the first its bracket."""
    return data.count(b",") + data.count(b"[") + data.count(b"{")


def too_many_values(what: str) -> str:
    """The message for a JSON text over :func:`json_values_bound`."""
    return (f"{what} holds more than {json_values_bound()} JSON values (numbers, nulls, ...), the most a JSON "
            f"map may (a quarter of the cell budget, TERREX_MAX_CELLS / --max-cells); send large maps as "
            f"base64 layers or HDF5")


def check_json_values(count: int, what: str) -> None:
    """Refuse (BudgetError) a JSON text of more than :func:`json_values_bound` values."""
    if count > json_values_bound():
        raise BudgetError(too_many_values(what))


def _base64_layer(name: str, value: Base64Layer) -> np.ndarray:
    height, width = value.shape
    check_map_cells(height, width, f"layer {name!r}")
    dtype = np.dtype(DTYPES[value.dtype])
    expected = height * width * dtype.itemsize
    if len(value.base64) != 4 * math.ceil(expected / 3):
        raise FormatError(f"layer {name!r}: {len(value.base64)} base64 characters cannot hold shape "
                          f"{value.shape} of {value.dtype} ({expected} bytes)")
    try:
        raw = base64.b64decode(value.base64, validate=True)
    except (binascii.Error, ValueError):
        raise FormatError(f"layer {name!r}: base64 is not valid") from None
    if len(raw) != expected:
        raise FormatError(f"layer {name!r}: {len(raw)} bytes do not make shape {value.shape} of {value.dtype}")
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


def _layer(name: str, value: Base64Layer | list) -> np.ndarray:
    array = _base64_layer(name, value) if isinstance(value, Base64Layer) else _nested_layer(name, value)
    array = array.astype(np.float32)
    if np.isinf(array).any():  # after the cast: 1e39 is finite in float64, not in float32
        raise FormatError(f"layer {name!r}: infinite values or values beyond float32's range "
                          "(use null for unknown cells)")
    return array


def native_map(payload: MapIn) -> TerrainMap:
    """A TerrainMap from Terrex's native JSON map (rows as in SPEC §3: row 0 at the bottom)."""
    layers = {name: _layer(name, value) for name, value in payload.layers.items()}
    try:
        terrain = TerrainMap(layers, payload.resolution, payload.origin[0], payload.origin[1], payload.frame)
    except MapError as exc:
        raise FormatError(str(exc)) from None
    if all(np.isnan(v).all() for v in terrain.layers.values()):
        raise FormatError("every cell of every layer is unknown (null)")
    return terrain


def map_from_json(payload: Any) -> tuple[TerrainMap, str]:
    """(map, source) from a decoded JSON body: native map or grid_map message."""
    from costmodel.importers import gridmap_from_json, is_gridmap_message

    if is_gridmap_message(payload):
        return gridmap_from_json(payload), "grid_map"
    if not isinstance(payload, dict):
        raise FormatError("a JSON map must be an object: a Terrex map {resolution, origin, frame, layers} "
                          "or a grid_map_msgs/GridMap message")
    try:
        parsed = MapIn.model_validate(payload)
    except ValidationError as exc:
        first = exc.errors()[0]
        where = ".".join(str(p) for p in first["loc"])
        raise FormatError(f"not a valid Terrex map: {where}: {first['msg']}") from None
    return native_map(parsed), "json"


def map_from_json_bytes(body: bytes, what: str = "the JSON map") -> tuple[TerrainMap, str]:
    """(map, source) from a JSON text, its parse bounded by :func:`check_json_values`."""
    check_json_values(json_values_in(body), what)
    try:
        payload = json.loads(body)
    except (UnicodeDecodeError, ValueError) as exc:
        raise FormatError(f"body is not valid JSON: {exc}") from None
    except RecursionError:
        raise FormatError("body is not a JSON map: it nests too deeply") from None
    return map_from_json(payload)


def map_from_file(path: Path, filename: str | None, *, resolution: float | None = None,
                  height_scale: float | None = None) -> tuple[TerrainMap, str]:
    """(map, source) from an uploaded file: a Terrex map/run HDF5 file, or (by the upload's
    file name) a format the map importers read: grid_map JSON or bag, PCD, .npy, PNG."""
    suffix = Path(filename or "").suffix.lower()
    if suffix == ".json":
        return map_from_json_bytes(path.read_bytes(), filename or "the JSON file")
    if suffix in IMPORTER_SUFFIXES:
        from costmodel.importers import import_map

        named = path.with_suffix(suffix)
        path.rename(named)
        try:
            return import_map(named, resolution=resolution, height_scale=height_scale), suffix.lstrip(".")
        finally:
            named.rename(path)
    check_hdf5(path, "an uploaded map (without a known file suffix)")
    return read_map(path), "hdf5"
