"""Maps from request payloads: Terrex native JSON, grid_map JSON (rosbridge), uploaded files."""

from __future__ import annotations

import base64
import binascii
import json
from pathlib import Path
from typing import Any

import numpy as np
from pydantic import ValidationError

from app.files import check_hdf5
from app.service.schemas import Base64Layer, MapIn
from costmodel import TerrainMap, read_map
from costmodel.errors import FormatError, MapError

DTYPES = {"float32": "<f4", "float64": "<f8"}
# Uploads whose suffix names a format of the map importers (costmodel.importers.import_map).
IMPORTER_SUFFIXES = (".json", ".pcd", ".npy", ".png", ".bag")


def _layer(name: str, value: Base64Layer | list) -> np.ndarray:
    if isinstance(value, Base64Layer):
        try:
            raw = base64.b64decode(value.base64, validate=True)
        except (binascii.Error, ValueError):
            raise FormatError(f"layer {name!r}: base64 is not valid") from None
        height, width = value.shape
        dtype = np.dtype(DTYPES[value.dtype])
        if len(raw) != height * width * dtype.itemsize:
            raise FormatError(f"layer {name!r}: {len(raw)} bytes do not make shape {value.shape} of {value.dtype}")
        array = np.frombuffer(raw, dtype=dtype).reshape(height, width)
    else:
        if not value or not all(isinstance(row, list) for row in value) or len({len(row) for row in value}) != 1:
            raise FormatError(f"layer {name!r}: rows must be non-empty lists of equal length")
        array = np.array(value, dtype=np.float64)  # null becomes NaN
    if np.isinf(array).any():
        raise FormatError(f"layer {name!r}: infinite values (use null for unknown cells)")
    return array.astype(np.float32)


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


def map_from_json_bytes(body: bytes) -> tuple[TerrainMap, str]:
    try:
        payload = json.loads(body)
    except (UnicodeDecodeError, ValueError) as exc:
        raise FormatError(f"body is not valid JSON: {exc}") from None
    return map_from_json(payload)


def map_from_file(path: Path, filename: str | None, *, resolution: float | None = None,
                  height_scale: float | None = None) -> tuple[TerrainMap, str]:
    """(map, source) from an uploaded file: a Terrex map/run HDF5 file, or (by the upload's
    file name) a format the map importers read: grid_map JSON or bag, PCD, .npy, PNG."""
    suffix = Path(filename or "").suffix.lower()
    if suffix == ".json":
        return map_from_json_bytes(path.read_bytes())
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
