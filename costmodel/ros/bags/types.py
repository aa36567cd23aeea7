"""Message types for reading and writing bags: rosbags typestores with the few definitions
Terrex needs beyond the standard ones, and plain dicts ↔ typed messages.

The standard stores (ROS 1 Noetic, ROS 2 Humble) lack ``grid_map_msgs`` and ``nav2_msgs``
(and Noetic ``tf2_msgs``); their ``.msg`` definitions, copied from grid_map (ROS 1 master
and ROS 2 branches), navigation2 and geometry2, are registered here. Reading a bag uses the
definitions stored in the bag first (``AnyReader``); these stores are the fallback for bags
without them.
"""

from __future__ import annotations

from collections.abc import Mapping
from functools import lru_cache
from typing import Any

import numpy as np
from rosbags.typesys import Stores, get_types_from_msg, get_typestore
from rosbags.typesys.base import Nodetype

GRIDMAP = "grid_map_msgs/msg/GridMap"
ODOMETRY = "nav_msgs/msg/Odometry"
TWIST = "geometry_msgs/msg/Twist"
TWIST_STAMPED = "geometry_msgs/msg/TwistStamped"
IMU = "sensor_msgs/msg/Imu"
POINTCLOUD2 = "sensor_msgs/msg/PointCloud2"
TF_TYPES = ("tf2_msgs/msg/TFMessage", "tf/msg/tfMessage")
PATH = "nav_msgs/msg/Path"
OCCUPANCY_GRID = "nav_msgs/msg/OccupancyGrid"
NAV2_COSTMAP = "nav2_msgs/msg/Costmap"

_ROS1_GRIDMAP = {
    "grid_map_msgs/msg/GridMapInfo": "std_msgs/Header header\nfloat64 resolution\nfloat64 length_x\n"
                                     "float64 length_y\ngeometry_msgs/Pose pose\n",
    GRIDMAP: "grid_map_msgs/GridMapInfo info\nstring[] layers\nstring[] basic_layers\n"
             "std_msgs/Float32MultiArray[] data\nuint16 outer_start_index\nuint16 inner_start_index\n",
    "tf2_msgs/msg/TFMessage": "geometry_msgs/TransformStamped[] transforms\n",
}
_ROS2_EXTRA = {
    "grid_map_msgs/msg/GridMapInfo": "float64 resolution\nfloat64 length_x\nfloat64 length_y\n"
                                     "geometry_msgs/Pose pose\n",
    GRIDMAP: "std_msgs/Header header\ngrid_map_msgs/GridMapInfo info\nstring[] layers\nstring[] basic_layers\n"
             "std_msgs/Float32MultiArray[] data\nuint16 outer_start_index\nuint16 inner_start_index\n",
    "nav2_msgs/msg/CostmapMetaData": "builtin_interfaces/Time map_load_time\nbuiltin_interfaces/Time update_time\n"
                                     "string layer\nfloat32 resolution\nuint32 size_x\nuint32 size_y\n"
                                     "geometry_msgs/Pose origin\n",
    NAV2_COSTMAP: "std_msgs/Header header\nnav2_msgs/CostmapMetaData metadata\nuint8[] data\n",
}
# numpy dtypes of ROS base types (ROS 1 ``char``/``byte`` are uint8/int8 as rosbags reads them)
_NUMPY = {"bool": np.bool_, "int8": np.int8, "uint8": np.uint8, "byte": np.uint8, "char": np.uint8,
          "int16": np.int16, "uint16": np.uint16, "int32": np.int32, "uint32": np.uint32,
          "int64": np.int64, "uint64": np.uint64, "float32": np.float32, "float64": np.float64}
# rosbridge's ROS 1 names for the fields of a time
_ALIASES = {"sec": "secs", "nanosec": "nsecs"}


@lru_cache(maxsize=2)
def typestore(ros: int):
    """The typestore for writing (and the fallback for reading) ROS ``ros`` (1 or 2) bags."""
    store = get_typestore(Stores.ROS1_NOETIC if ros == 1 else Stores.ROS2_HUMBLE)
    types: dict = {}
    for name, text in (_ROS1_GRIDMAP if ros == 1 else _ROS2_EXTRA).items():
        if name not in store.fielddefs:
            types.update(get_types_from_msg(text, name))
    store.register(types)
    return store


def build_message(store, msgtype: str, value: Mapping[str, Any] | None) -> Any:
    """The typed message ``msgtype`` of ``store`` holding ``value`` (a rosbridge-style dict).

    Missing fields take their defaults (0, "", empty sequences, default sub-messages), so one
    dict with ROS 2 names serves both ROS versions (a ROS 1 header's ``seq`` is 0); ROS 1's
    ``secs``/``nsecs`` are accepted for ``sec``/``nanosec``; ``None`` in a float sequence is NaN.
    """
    value = value or {}
    fields = {}
    for name, (kind, detail) in store.fielddefs[msgtype][1]:
        given = value.get(name, value.get(_ALIASES.get(name, name)))
        fields[name] = _field(store, kind, detail, given)
    return store.types[msgtype](**fields)


def _field(store, kind: Nodetype, detail: Any, given: Any) -> Any:
    if kind == Nodetype.NAME:
        return build_message(store, detail, given)
    if kind == Nodetype.BASE:
        base = detail[0]
        if base == "string":
            return "" if given is None else str(given)
        if base == "bool":
            return bool(given)
        return _NUMPY[base](0 if given is None else given).item()
    (sub_kind, sub_detail), length = detail
    items = [] if given is None else given
    if sub_kind == Nodetype.BASE and sub_detail[0] != "string":
        dtype = _NUMPY[sub_detail[0]]
        if isinstance(items, np.ndarray):
            array = items.astype(dtype, copy=False).ravel()
        elif np.issubdtype(dtype, np.floating):
            array = np.array([np.nan if item is None else item for item in items], dtype=dtype)
        else:
            array = np.asarray(items, dtype=dtype)
        if kind == Nodetype.ARRAY and array.size == 0:
            array = np.zeros(length, dtype=dtype)   # an unset fixed-size array (a covariance)
        return array
    values = [_field(store, sub_kind, sub_detail, item) for item in items]
    if kind == Nodetype.ARRAY and len(values) < length:
        values += [_field(store, sub_kind, sub_detail, None) for _ in range(length - len(values))]
    return values

