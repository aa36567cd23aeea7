"""Bags written with rosbags: Terrex's outputs for Foxglove or RViz, and run files as bags.

* :func:`write_bag` — messages (``(topic, msgtype, stamp_ns, dict)``, the dicts of
  :mod:`costmodel.ros.outputs`) to a ROS 1 ``.bag`` or a ROS 2 bag (``sqlite3`` or ``mcap``
  storage);
* :func:`output_messages` — a map with its costmap and a path as the topics
  ``/terrex/map`` (``grid_map_msgs/GridMap``: the map's layers and ``cost``),
  ``/terrex/costmap`` (``nav_msgs/OccupancyGrid``), ``/terrex/nav2_costmap``
  (``nav2_msgs/Costmap``) and ``/terrex/path`` (``nav_msgs/Path``);
* :func:`run_messages` — a run as a robot would have recorded it: odometry, commands, IMU,
  its map (a GridMap or a PointCloud2 of the cell centres) and its feet as tf frames: what
  ``terrex export-bag`` writes and what the tests of ``import-bag`` read back.
"""

from __future__ import annotations

import os
from collections.abc import Iterable, Sequence
from pathlib import Path

import numpy as np
from scipy.spatial.transform import Rotation

from costmodel.ros import outputs as ros_outputs
from costmodel.core.errors import TerrexError
from costmodel.ros.bags import types
from costmodel.core.run import Run, Trajectory
from costmodel.core.terrain_map import ELEVATION, TerrainMap

Message = tuple[str, str, int, dict]
STORAGES = ("sqlite3", "mcap")
# 2023-11-14T22:13:20Z: a plausible recording time (ROS tools treat a zero stamp as "unset")
DEFAULT_START_NS = 1_700_000_000 * 1_000_000_000
OUTPUT_TOPICS = {"map": "/terrex/map", "costmap": "/terrex/costmap", "nav2_costmap": "/terrex/nav2_costmap",
                 "path": "/terrex/path"}


def write_bag(path: str | os.PathLike, messages: Iterable[Message], *, ros: int = 2,
              storage: str = "mcap") -> Path:
    """Write ``messages`` in stamp order to a new bag at ``path``: a ROS 1 bag file (``ros=1``)
    or a ROS 2 bag folder with ``storage`` ``"sqlite3"`` or ``"mcap"`` (``ros=2``). Each topic
    gets the type of its first message; an existing ``path`` is refused."""
    path = Path(path)
    if path.exists():
        raise TerrexError(f"{path} exists already; bags are never overwritten")
    if ros not in (1, 2):
        raise TerrexError(f"ROS version must be 1 or 2, got {ros!r}")
    if ros == 2 and storage not in STORAGES:
        raise TerrexError(f"ROS 2 bag storage must be one of {', '.join(STORAGES)}, got {storage!r}")
    store = types.typestore(ros)
    path.parent.mkdir(parents=True, exist_ok=True)
    if ros == 1:
        from rosbags.rosbag1 import Writer

        writer = Writer(path)
        serialize = store.serialize_ros1
    else:
        from rosbags.rosbag2 import StoragePlugin, Writer

        plugin = StoragePlugin.MCAP if storage == "mcap" else StoragePlugin.SQLITE3
        writer = Writer(path, version=Writer.VERSION_LATEST, storage_plugin=plugin)
        serialize = store.serialize_cdr
    connections: dict[str, object] = {}
    with writer:
        for topic, msgtype, stamp_ns, value in sorted(messages, key=lambda m: m[2]):
            if topic not in connections:
                connections[topic] = writer.add_connection(topic, msgtype, typestore=store)
            message = types.build_message(store, msgtype, value)
            writer.write(connections[topic], int(stamp_ns), serialize(message, msgtype))
    return path


def mcap_bytes(messages: Iterable[Message]) -> bytes:
    """The ``.mcap`` file of a ROS 2 MCAP bag of ``messages`` (for a download; Foxglove opens
    the file alone), written through a temporary folder."""
    import tempfile

    with tempfile.TemporaryDirectory(prefix="terrex-mcap-") as folder:
        bag = write_bag(Path(folder) / "terrex", messages, ros=2, storage="mcap")
        return (bag / "terrex.mcap").read_bytes()


# --- Terrex's outputs ------------------------------------------------------------------------

def output_messages(terrain: TerrainMap, costs: np.ndarray, *, sigma: np.ndarray | None = None,
                    path_xy: np.ndarray | None = None, path_yaw: np.ndarray | None = None,
                    stamp_ns: int = DEFAULT_START_NS, free: float = ros_outputs.FREE_COST,
                    lethal: float = ros_outputs.LETHAL_COST, inflation_m: float | None = None,
                    p_stuck: np.ndarray | None = None, lethal_p: float | None = None,
                    cost_layer: str = "cost") -> list[Message]:
    """The map with ``cost`` (and ``cost_sigma``, ``p_stuck``: ``ros_outputs.output_layers``)
    layers, the costmap as OccupancyGrid and as nav2 Costmap (cells whose ``p_stuck`` is above
    ``lethal_p`` lethal), and (given) the path, all at ``stamp_ns``, on :data:`OUTPUT_TOPICS`."""
    extra = ros_outputs.output_layers(costs, sigma, p_stuck, cost_layer)
    stuck = ros_outputs.lethal_cells(p_stuck, lethal_p)
    messages = [
        (OUTPUT_TOPICS["map"], types.GRIDMAP, stamp_ns,
         ros_outputs.gridmap_message(terrain, extra, stamp_ns=stamp_ns, as_arrays=True)),
        (OUTPUT_TOPICS["costmap"], types.OCCUPANCY_GRID, stamp_ns,
         ros_outputs.occupancy_grid_message(costs, terrain, free=free, lethal=lethal, stamp_ns=stamp_ns, stuck=stuck)),
        (OUTPUT_TOPICS["nav2_costmap"], types.NAV2_COSTMAP, stamp_ns,
         ros_outputs.nav2_costmap_message(costs, terrain, free=free, lethal=lethal, inflation_m=inflation_m,
                                          stamp_ns=stamp_ns, stuck=stuck)),
    ]
    if path_xy is not None:
        messages.append((OUTPUT_TOPICS["path"], types.PATH, stamp_ns,
                         ros_outputs.path_message(path_xy, path_yaw, terrain.frame, stamp_ns=stamp_ns)))
    return messages


# --- runs as bags ----------------------------------------------------------------------------

def quaternions(roll: np.ndarray, pitch: np.ndarray, yaw: np.ndarray) -> np.ndarray:
    """``[N, 4]`` (x, y, z, w) of ZYX Euler angles."""
    return Rotation.from_euler("ZYX", np.column_stack([yaw, pitch, roll])).as_quat()


def _point(v: Sequence[float]) -> dict:
    return {"x": float(v[0]), "y": float(v[1]), "z": float(v[2])}


def _quaternion(q: Sequence[float]) -> dict:
    return {"x": float(q[0]), "y": float(q[1]), "z": float(q[2]), "w": float(q[3])}


def stamps_ns(t: np.ndarray, start_ns: int = DEFAULT_START_NS) -> np.ndarray:
    """Times in seconds → int64 ns after ``start_ns`` (rounded to the ns)."""
    return start_ns + np.rint(np.asarray(t, dtype=np.float64) * 1e9).astype(np.int64)


def odometry_messages(trajectory: Trajectory, frame: str, *, topic: str = "/odom", child: str = "base_link",
                      start_ns: int = DEFAULT_START_NS, attitude: bool = True) -> list[Message]:
    """``nav_msgs/Odometry`` per pose; ``attitude=False`` keeps only the yaw (planar odometry)."""
    zero = np.zeros(len(trajectory))
    quats = quaternions(trajectory.roll if attitude else zero, trajectory.pitch if attitude else zero, trajectory.yaw)
    return [(topic, types.ODOMETRY, int(stamp), {
        "header": {"stamp": ros_outputs.stamp(stamp), "frame_id": frame}, "child_frame_id": child,
        "pose": {"pose": {"position": {"x": x, "y": y, "z": z}, "orientation": _quaternion(q)}}})
        for stamp, x, y, z, q in zip(stamps_ns(trajectory.t, start_ns), trajectory.x.tolist(),
                                     trajectory.y.tolist(), trajectory.z.tolist(), quats)]


def command_messages(t: np.ndarray, v_cmd: np.ndarray, *, topic: str = "/cmd_vel", stamped: bool = False,
                     frame: str = "base_link", start_ns: int = DEFAULT_START_NS) -> list[Message]:
    """``geometry_msgs/Twist`` (or ``TwistStamped``) per time, ``linear.x`` = the command."""
    out = []
    for stamp, v in zip(stamps_ns(t, start_ns), np.asarray(v_cmd, dtype=np.float64).tolist()):
        twist = {"linear": {"x": v}}
        if stamped:
            out.append((topic, types.TWIST_STAMPED, int(stamp),
                        {"header": {"stamp": ros_outputs.stamp(stamp), "frame_id": frame}, "twist": twist}))
        else:
            out.append((topic, types.TWIST, int(stamp), twist))
    return out


def imu_messages(trajectory: Trajectory, *, topic: str = "/imu", frame: str = "imu_link",
                 yaw_offset: float = 0.0, start_ns: int = DEFAULT_START_NS) -> list[Message]:
    """``sensor_msgs/Imu`` orientation per pose (the yaw turned by ``yaw_offset``: an IMU's yaw
    has its own reference)."""
    quats = quaternions(trajectory.roll, trajectory.pitch, trajectory.yaw + yaw_offset)
    return [(topic, types.IMU, int(stamp), {"header": {"stamp": ros_outputs.stamp(stamp), "frame_id": frame},
                                            "orientation": _quaternion(q)})
            for stamp, q in zip(stamps_ns(trajectory.t, start_ns), quats)]


def feet_tf_messages(trajectory: Trajectory, frame: str, names: Sequence[str], *, topic: str = "/tf",
                     start_ns: int = DEFAULT_START_NS) -> list[Message]:
    """One ``tf2_msgs/TFMessage`` per pose placing each foot frame at its position."""
    if trajectory.feet is None:
        raise TerrexError("the trajectory has no foot positions")
    if len(names) != trajectory.feet.shape[1]:
        raise TerrexError(f"{len(names)} foot frame names for {trajectory.feet.shape[1]} feet")
    identity = {"x": 0.0, "y": 0.0, "z": 0.0, "w": 1.0}
    out = []
    for stamp, feet in zip(stamps_ns(trajectory.t, start_ns), trajectory.feet):
        head = {"stamp": ros_outputs.stamp(stamp), "frame_id": frame}
        out.append((topic, types.TF_TYPES[0], int(stamp), {"transforms": [
            {"header": head, "child_frame_id": name, "transform": {"translation": _point(p), "rotation": identity}}
            for name, p in zip(names, feet)]}))
    return out


def cloud_message(terrain: TerrainMap, stamp_ns: int, *, lightness: float = 50.0) -> dict:
    """``sensor_msgs/PointCloud2`` of the known cells' centres at their elevation (x y z as
    float32, and a packed ``rgb`` from Lab ``(lightness, a, b)`` when the map has a and b)."""
    from skimage.color import lab2rgb

    elevation = terrain.layer(ELEVATION)
    rows, cols = np.nonzero(np.isfinite(elevation))
    x, y = terrain.cell_centers(rows, cols)
    columns = {"x": x, "y": y, "z": elevation[rows, cols]}
    coloured = "a" in terrain.layers and "b" in terrain.layers
    names = ["x", "y", "z"] + (["rgb"] if coloured else [])
    record = np.zeros(rows.size, dtype={"names": names, "formats": ["<f4"] * len(names)})
    for name, values in columns.items():
        record[name] = values
    if coloured:
        lab = np.stack([np.full(rows.size, lightness), np.nan_to_num(terrain.layer("a")[rows, cols]),
                        np.nan_to_num(terrain.layer("b")[rows, cols])], axis=-1)
        rgb = np.rint(lab2rgb(lab.reshape(-1, 1, 3)).reshape(-1, 3) * 255).astype(np.uint32)
        record["rgb"] = ((rgb[:, 0] << 16) | (rgb[:, 1] << 8) | rgb[:, 2]).view(np.float32)
    fields = [{"name": name, "offset": 4 * k, "datatype": 7, "count": 1} for k, name in enumerate(names)]
    return {"header": {"stamp": ros_outputs.stamp(stamp_ns), "frame_id": terrain.frame}, "height": 1,
            "width": int(rows.size), "fields": fields, "is_bigendian": False, "point_step": 4 * len(names),
            "row_step": 4 * len(names) * int(rows.size), "data": record.view(np.uint8), "is_dense": True}


def run_messages(run: Run, *, ros: int = 2, start_ns: int = DEFAULT_START_NS, imu: bool = True,
                 map_as: str = "grid_map", stamped_cmd: bool = False, feet: Sequence[str] | None = None
                 ) -> list[Message]:
    """``run`` as a recording: ``/odom`` and ``/cmd_vel`` at each pose, ``/imu`` (optional),
    the map once at the first pose (``map_as`` ``"grid_map"`` on ``/grid_map`` or ``"cloud"``
    on ``/cloud``) and, with ``feet`` (frame names), the feet on ``/tf``. Pose times are the
    run's ``t`` after ``start_ns``; ``ros``: the ROS version of the bag (the GridMap's layout)."""
    trajectory, frame = run.trajectory, run.map.frame
    messages = odometry_messages(trajectory, frame, start_ns=start_ns)
    messages += command_messages(trajectory.t, trajectory.v_cmd, stamped=stamped_cmd, start_ns=start_ns)
    if imu:
        messages += imu_messages(trajectory, start_ns=start_ns)
    first = int(stamps_ns(trajectory.t[:1], start_ns)[0])
    if map_as == "grid_map":
        messages.append(("/grid_map", types.GRIDMAP, first,
                         ros_outputs.gridmap_message(run.map, ros=ros, stamp_ns=first, as_arrays=True)))
    elif map_as == "cloud":
        messages.append(("/cloud", types.POINTCLOUD2, first, cloud_message(run.map, first)))
    elif map_as != "none":
        raise TerrexError(f"map_as must be grid_map, cloud or none, got {map_as!r}")
    if feet:
        messages += feet_tf_messages(trajectory, frame, feet, start_ns=start_ns)
    return messages
