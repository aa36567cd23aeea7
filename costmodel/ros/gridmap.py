"""ROS ``grid_map_msgs/GridMap`` messages (rosbridge JSON or a ROS 1 bag) to Terrex maps.

grid_map's conventions (grid_map_core, GridMapRosConverter, GridMapMsgHelpers):

* a layer is an Eigen matrix of ``size_x = length_x / resolution`` rows and
  ``size_y = length_y / resolution`` columns; matrix index ``(i, j)`` grows towards
  **-x** and **-y**: index ``(0, 0)`` is the cell with the largest x and y, and the map's
  ``pose.position`` is its centre;
* each layer is sent as a ``Float32MultiArray`` whose first ``layout.dim`` label says the
  storage order: ``column_index`` = column-major (Eigen's default; outer dimension = the
  column j), ``row_index`` = row-major;
* the storage is a circular buffer: matrix index ``(i, j)`` is stored at
  ``((i + outer_start_index) mod size_x, (j + inner_start_index) mod size_y)``
  (``toMessage`` writes ``getStartIndex()(0)`` and ``(1)`` into these fields);
* NaN (``null`` in JSON) marks an empty cell; a cell is valid when every ``basic_layers``
  layer is finite there.

Terrex's map has row 0 at the lowest y and column 0 at the lowest x (SPEC §3), so the
unwrapped matrix ``U`` becomes ``elevation[row, col] = U[size_x - 1 - col, size_y - 1 - row]``
and ``origin = position - size * resolution / 2``.
"""

from __future__ import annotations

import contextlib
import dataclasses
import os
import tempfile
from collections.abc import Iterator, Mapping
from pathlib import Path
from typing import Any

import numpy as np

from costmodel.core.budget import check_map_cells
from costmodel.core.errors import FormatError, TerrexError
from costmodel.io.importers.colour import lab_ab, unpack_rgb
from costmodel.core.terrain_map import ELEVATION, TerrainMap

GRIDMAP_MSGTYPE = "grid_map_msgs/msg/GridMap"
_LAYOUTS = ("column_index", "row_index")
# length / resolution must give a whole number of cells up to float noise (3.5999999999999996 / 0.03)
_SIZE_TOLERANCE = 1e-3


def rosbridge_message(payload: Any) -> Any:
    """The message inside a rosbridge ``{"op": "publish", "msg": {...}}`` envelope, or
    ``payload`` itself when it is not one."""
    if isinstance(payload, Mapping) and "msg" in payload and "info" not in payload:
        return payload["msg"]
    return payload


def is_gridmap_message(payload: Any) -> bool:
    """Whether ``payload`` looks like a rosbridge ``grid_map_msgs/GridMap`` (bare or in its
    envelope): ``info`` and a list of layer names. :func:`gridmap_from_json` checks the rest."""
    message = rosbridge_message(payload)
    return isinstance(message, Mapping) and "info" in message and isinstance(message.get("layers"), list)


def gridmap_from_json(message: Mapping[str, Any]) -> TerrainMap:
    """A Terrex map from a ``grid_map_msgs/GridMap`` as rosbridge sends it (a JSON dict).

    Accepts ROS 1 (``info.header``) and ROS 2 (top-level ``header``) messages, and a
    rosbridge ``{"op": "publish", "msg": {...}}`` envelope. Keeps every layer under its
    name (``elevation`` is required), turns a packed ``color`` layer into Lab ``a`` and
    ``b``, and blanks (NaN) the cells where a basic layer is unknown. Errors name the field.
    """
    message = rosbridge_message(message)
    if not isinstance(message, Mapping):
        raise FormatError("grid_map message must be a JSON object")
    info = _field(message, "info", Mapping)
    resolution = _number(info, "resolution", "info.resolution")
    if not (np.isfinite(resolution) and resolution > 0):
        raise FormatError(f"grid_map message: info.resolution must be positive, got {resolution}")
    length_x = _number(info, "length_x", "info.length_x")
    length_y = _number(info, "length_y", "info.length_y")
    pose = _field(info, "pose", Mapping, "info.pose")
    position = _field(pose, "position", Mapping, "info.pose.position")
    centre_x = _number(position, "x", "info.pose.position.x")
    centre_y = _number(position, "y", "info.pose.position.y")
    _check_orientation(pose.get("orientation"))

    names = [str(name) for name in _field(message, "layers", list)]
    arrays = _field(message, "data", list)
    if len(names) != len(arrays):
        raise FormatError(f"grid_map message: {len(names)} layers but {len(arrays)} data arrays")
    # the declared size, checked against the cell budget before any layer is allocated
    check_map_cells(length_y / resolution, length_x / resolution, "grid_map message (info.length_y x info.length_x)",
                    layers=max(len(names), 1))
    size_x = _cells(length_x, resolution, "length_x")
    size_y = _cells(length_y, resolution, "length_y")
    if ELEVATION not in names:
        raise FormatError(f"grid_map message has no {ELEVATION!r} layer (layers: {', '.join(names) or 'none'})")
    start = (_index(message, "outer_start_index", size_x), _index(message, "inner_start_index", size_y))

    layers: dict[str, np.ndarray] = {}
    for name, array in zip(names, arrays):
        stored = _matrix(array, name, size_x, size_y)
        unwrapped = np.roll(stored, shift=(-start[0], -start[1]), axis=(0, 1))
        layers[name] = np.ascontiguousarray(unwrapped[::-1, ::-1].T)

    basic = [str(name) for name in (_field(message, "basic_layers", list) if message.get("basic_layers") else [])]
    unknown_basic = [name for name in basic if name not in layers]
    if unknown_basic:
        raise FormatError(f"grid_map message: basic layer {unknown_basic[0]!r} is not among the layers")
    if basic:
        invalid = ~np.logical_and.reduce([np.isfinite(layers[name]) for name in basic])
        for values in layers.values():
            values[invalid] = np.nan
    if "color" in layers:
        a, b = lab_ab(_color_rgb(layers.pop("color")))
        layers.setdefault("a", a.astype(np.float32))
        layers.setdefault("b", b.astype(np.float32))

    terrain = TerrainMap(layers, resolution, centre_x - size_x * resolution / 2,
                         centre_y - size_y * resolution / 2, _frame(message, info))
    terrain.require_known(ELEVATION)
    return terrain


@contextlib.contextmanager
def _as_bag_name(path: Path) -> Iterator[Path]:
    """``path``, or a link to it named ``*.bag``: rosbags' AnyReader takes any other name for a
    ROS 2 bag folder, and a ROS 1 bag chosen by its content may have any name."""
    if path.suffix == ".bag":
        yield path
        return
    with tempfile.TemporaryDirectory(prefix="terrex-bag-") as folder:
        link = Path(folder) / "input.bag"
        link.symlink_to(path.resolve())
        yield link


def gridmap_from_bag(path: str | os.PathLike, topic: str | None = None) -> TerrainMap:
    """The last ``grid_map_msgs/GridMap`` message of a ROS 1 bag (or ``topic`` only), as a map.

    Read with ``rosbags`` (``costmodel.ros.bags.reader.open_bag``: message definitions from the
    bag, Terrex's Noetic typestore as fallback, declarations bounded), then converted exactly as
    :func:`gridmap_from_json`.
    """
    from costmodel.ros.bags.reader import open_bag

    path = Path(path)
    if not path.is_file():
        raise FormatError(f"{path}: no such file")
    try:
        with _as_bag_name(path) as bag, open_bag(bag) as reader:
            connections = [c for c in reader.connections
                           if c.msgtype == GRIDMAP_MSGTYPE and (topic is None or c.topic == topic)]
            if not connections:
                topics = ", ".join(sorted(f"{c.topic} ({c.msgtype})" for c in reader.connections)) or "none"
                wanted = f" on topic {topic}" if topic else ""
                raise FormatError(f"{path}: no grid_map_msgs/GridMap message{wanted} (topics: {topics})")
            last = None
            for connection, _, raw in reader.messages(connections=connections):
                last = (connection, raw)
            if last is None:
                raise FormatError(f"{path}: the grid_map topic holds no message")
            message = reader.deserialize(last[1], last[0].msgtype)
    except TerrexError as exc:  # the bag named by its own path, not the link's
        raise type(exc)(str(exc).replace(str(bag), str(path))) from None
    except Exception as exc:  # noqa: BLE001 - rosbags raises many kinds of error on corrupt bytes
        raise FormatError(f"{path}: not a readable ROS 1 bag ({type(exc).__name__}: {exc})") from None
    try:
        return gridmap_from_json(message_to_dict(message))
    except FormatError as exc:
        raise FormatError(f"{path}: {exc}") from None


def message_to_dict(message: Any) -> Any:
    """A rosbags message (nested dataclasses) as the plain dict rosbridge would send."""
    if dataclasses.is_dataclass(message):
        return {f.name: message_to_dict(getattr(message, f.name)) for f in dataclasses.fields(message)}
    if isinstance(message, (list, tuple)):
        return [message_to_dict(item) for item in message]
    return message


# --- helpers ---------------------------------------------------------------------------------

def _field(obj: Mapping[str, Any], key: str, kind: type, where: str | None = None) -> Any:
    where = where or key
    if key not in obj:
        raise FormatError(f"grid_map message: {where} is missing")
    value = obj[key]
    if kind is list and isinstance(value, np.ndarray):
        return list(value)
    if not isinstance(value, kind):
        raise FormatError(f"grid_map message: {where} must be {'a list' if kind is list else 'an object'}")
    return value


def _number(obj: Mapping[str, Any], key: str, where: str) -> float:
    if key not in obj:
        raise FormatError(f"grid_map message: {where} is missing")
    try:
        value = float(obj[key])
    except (TypeError, ValueError):
        raise FormatError(f"grid_map message: {where} must be a number, got {obj[key]!r}") from None
    if not np.isfinite(value):
        raise FormatError(f"grid_map message: {where} must be finite")
    return value


def _cells(length: float, resolution: float, name: str) -> int:
    cells = length / resolution
    if round(cells) < 1 or abs(cells - round(cells)) > _SIZE_TOLERANCE:
        raise FormatError(f"grid_map message: info.{name} = {length} is not a whole number of "
                          f"{resolution} m cells")
    return int(round(cells))


def _integer(value: Any, where: str) -> int:
    try:
        number = float(value)
        if not number.is_integer():
            raise ValueError
        return int(number)
    except (TypeError, ValueError, OverflowError):
        raise FormatError(f"grid_map message: {where} must be an integer, got {value!r}") from None


def _index(message: Mapping[str, Any], key: str, size: int) -> int:
    index = _integer(message.get(key, 0), key)
    if not 0 <= index < size:
        raise FormatError(f"grid_map message: {key} = {index} lies outside the buffer of {size} cells")
    return index


def _check_orientation(orientation: Any) -> None:
    # grid_map maps are axis-aligned; toMessage always writes the identity.
    if orientation is None:
        return
    try:
        q = np.array([float(orientation.get(k, 0.0)) for k in ("x", "y", "z", "w")])
    except (AttributeError, TypeError, ValueError):
        raise FormatError("grid_map message: info.pose.orientation must hold numbers x, y, z, w") from None
    if not (np.allclose(q[:3], 0.0, atol=1e-6) and (abs(abs(q[3]) - 1.0) < 1e-6 or q[3] == 0.0)):
        raise FormatError(f"grid_map message: info.pose.orientation must be the identity "
                          f"(grid maps are axis-aligned), got {q.tolist()}")


def _matrix(array: Any, name: str, size_x: int, size_y: int) -> np.ndarray:
    """The stored ``[size_x, size_y]`` matrix of one layer (still circularly shifted)."""
    where = f"layer {name!r}"
    if not isinstance(array, Mapping):
        raise FormatError(f"grid_map message: data of {where} must be a Float32MultiArray object")
    layout = _field(array, "layout", Mapping, f"{where} layout")
    dims = _field(layout, "dim", list, f"{where} layout.dim")
    if len(dims) != 2 or not all(isinstance(d, Mapping) for d in dims):
        raise FormatError(f"grid_map message: {where} layout.dim must have two dimensions")
    label = str(dims[0].get("label", ""))
    if label not in _LAYOUTS:
        raise FormatError(f"grid_map message: {where} layout.dim[0].label must be column_index or "
                          f"row_index, got {label!r}")
    outer, inner = (size_y, size_x) if label == "column_index" else (size_x, size_y)
    if "size" not in dims[0] or "size" not in dims[1]:
        raise FormatError(f"grid_map message: {where} layout.dim sizes are missing")
    sizes = (_integer(dims[0]["size"], f"{where} layout.dim[0].size"),
             _integer(dims[1]["size"], f"{where} layout.dim[1].size"))
    if sizes != (outer, inner):
        raise FormatError(f"grid_map message: {where} layout is {sizes[0]} x {sizes[1]} ({label} first), "
                          f"info says {outer} x {inner}")
    offset = _integer(layout.get("data_offset") or 0, f"{where} layout.data_offset")
    if offset < 0:
        raise FormatError(f"grid_map message: {where} layout.data_offset must not be negative")
    values = array.get("data")
    if values is None or isinstance(values, (str, bytes)):
        raise FormatError(f"grid_map message: data of {where} must be a list of numbers")
    try:
        # null (JSON) becomes NaN here; signalling NaNs (from a bag) would warn on the cast
        with np.errstate(invalid="ignore"):
            flat = np.asarray(values if isinstance(values, np.ndarray) else list(values), dtype=np.float64)
    except (TypeError, ValueError):
        raise FormatError(f"grid_map message: data of {where} holds a value that is not a number") from None
    if flat.ndim != 1 or flat.size < offset + outer * inner:
        raise FormatError(f"grid_map message: data of {where} has {flat.size} values, "
                          f"{offset} + {outer} x {inner} expected")
    block = flat[offset:offset + outer * inner].reshape(outer, inner)
    # grid_map marks empty cells with NaN; an infinite or out-of-float32 value is no height either
    block = np.where(np.abs(block) <= np.finfo(np.float32).max, block, np.nan).astype(np.float32)
    return block.T if label == "column_index" else block


def _color_rgb(packed: np.ndarray) -> np.ndarray:
    rgb = unpack_rgb(np.nan_to_num(packed, nan=0.0))
    rgb[~np.isfinite(packed)] = np.nan
    return rgb


def _frame(message: Mapping[str, Any], info: Mapping[str, Any]) -> str:
    for owner in (info, message):
        header = owner.get("header")
        if isinstance(header, Mapping) and header.get("frame_id"):
            return str(header["frame_id"])
    return "map"
