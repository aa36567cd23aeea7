"""Maps from request payloads: Terrex native JSON, grid_map JSON (rosbridge), uploaded files.

The maps are decoded by the core (``costmodel.io.importers``: native JSON, grid_map, the file
importers), which allocates nothing of a map's size before its declared size passed the cell
budget (``costmodel.core.budget``). A JSON body's parse is bounded too: before it is parsed (as it streams in, for the
map routes' JSON bodies: app/service/limits.py) its count of JSON values is bounded by
:func:`json_values_bound`, since each parsed value costs ~30 bytes of Python objects.
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

from typing import TYPE_CHECKING

from app.files import check_hdf5
from costmodel import TerrainMap, read_map
from costmodel.core.budget import BudgetError, max_cells
from costmodel.core.errors import FormatError
from costmodel.io.importers.native import native_map as core_native_map
from costmodel.io.importers.sniff import SUFFIX_FORMATS, read_head, sniff

if TYPE_CHECKING:  # (the service's schemas load the training recipes: parse workers need neither)
    from app.service.schemas import MapIn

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


def native_map(payload: MapIn) -> TerrainMap:
    """A TerrainMap from Terrex's native JSON map (rows as in SPEC §3: row 0 at the bottom),
    decoded by the core (:func:`costmodel.io.importers.native_map`) once pydantic checked its fields."""
    return core_native_map(payload.layers, payload.resolution, payload.origin, payload.frame)


def map_from_json(payload: Any) -> tuple[TerrainMap, str]:
    """(map, source) from a decoded JSON body: native map or grid_map message, told apart and
    checked field by field by the core (``costmodel.io.importers.map_from_json``)."""
    from costmodel.ros.gridmap import is_gridmap_message
    from costmodel.io.importers import map_from_json as core_map_from_json

    return core_map_from_json(payload), "grid_map" if is_gridmap_message(payload) else "json"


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
    """(map, source) from an uploaded file, its format read from its content (the upload's file
    name only when the content says nothing): a Terrex map/run HDF5 file (at its own
    resolution), a JSON map (as a JSON body), or a format the map importers read: grid_map bag,
    PCD, .npy, PNG. Bad content is a :class:`FormatError`."""
    head = read_head(path)
    kind = sniff(head) or SUFFIX_FORMATS.get(Path(filename or "").suffix.lower())
    if kind == "json":
        return map_from_json_bytes(path.read_bytes(), filename or "the JSON file")
    if kind in (None, "hdf5"):
        check_hdf5(path, "an uploaded map (of no format known by its content or file name)")
        return read_map(path), "hdf5"
    from costmodel.io.importers import import_map

    return import_map(path, format=kind, resolution=resolution, height_scale=height_scale), kind
