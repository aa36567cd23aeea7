"""A robot's experience from a bag: trajectory, commands, attitude and map → runs.

What is read (docs/formats.md, "Runs from ROS bags", documents it in full):

* the **trajectory** from ``nav_msgs/Odometry`` (``pose.pose``, in ``header.frame_id``) or
  from tf (``WORLD`` → ``BODY`` through ``/tf`` and ``/tf_static``);
* the **commanded speed** from ``geometry_msgs/Twist`` (timed by the bag's record time) or
  ``TwistStamped`` (``header.stamp``): ``linear.x``, held until the next command and for at
  most :data:`CMD_TIMEOUT_S` (then 0: no command);
* **roll and pitch** from ``sensor_msgs/Imu`` orientations when an IMU topic is used, yaw
  always from the trajectory (an IMU's yaw is relative to its own start or to magnetic north,
  not to the map); without an IMU all three from the trajectory's orientation;
* **foot positions** (legged robots, the ``angle`` cost) from tf frames;
* the **map** from the last ``grid_map_msgs/GridMap`` message or from every
  ``sensor_msgs/PointCloud2`` message (binned together, :mod:`costmodel.ros.bags.clouds`), or a
  map file given instead.

Resampling: poses are placed on the grid ``t_k = t_0 + k / POSE_RATE_HZ`` (``t_0`` the
first trajectory message) in integer nanoseconds; each pose is interpolated between the two
trajectory messages around it (:mod:`costmodel.ros.bags.series`: position linearly, orientation
by slerp), so a pose at a message's stamp is that message, and between messages ``Δ`` s apart
the position differs from the true one by at most ``Δ² · max|a| / 8`` (the linear
interpolation bound, ``a`` the acceleration). Runs are split where a pose has no value: in a
gap (trajectory, IMU or foot messages more than :data:`GAP_S` apart) or outside a topic's
time span; and at **stops**: at least :data:`STOP_S` of poses with no forward command and a
speed (over the velocity cost's 1 s frame) below :data:`STOP_SPEED`; stopped poses are
dropped. Pieces shorter than :data:`MIN_RUN_S` are dropped. Each run gets the robot's cost
methods (``costmodel.core.costs.compute_costs``) on its own poses.

This module chooses the topics and reads the map; the first pass over the bag is
:mod:`costmodel.ros.bags.signals`, the cutting into runs (and the thresholds above)
:mod:`costmodel.ros.bags.runs`.
"""

from __future__ import annotations

import os
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np

from costmodel.core.budget import check_map_cells
from costmodel.core.errors import FormatError, TerrexError
from costmodel.core.resample import resample, same_grid
from costmodel.core.robots import RobotProfile
from costmodel.core.terrain_map import TerrainMap
from costmodel.ros.bags import types
from costmodel.ros.bags.clouds import CloudAccumulator, cloud_points
from costmodel.ros.bags.reader import (Progress, Topic, bag_path, choose_topic, header_stamp, open_bag, read_messages,
                                     topics_of)
from costmodel.ros.bags.runs import GAP_S, NS, BagImport, runs_from_signals
from costmodel.ros.bags.signals import Signals, read_signals
from costmodel.ros.gridmap import gridmap_from_json, message_to_dict


def import_bag(path: str | os.PathLike, robot: RobotProfile, *, odom: str | None = None,
               tf: tuple[str, str] | None = None, cmd: str | None = None, imu: str | None = None,
               map_topic: str | None = None, cloud: str | None = None, feet: tuple[str, ...] | None = None,
               terrain: TerrainMap | None = None, resolution: float | None = None, area: str | None = None,
               ignore_frames: bool = False, progress: Progress | None = None,
               total: Callable[[int], None] | None = None) -> BagImport:
    """The runs of ``robot`` recorded in the bag at ``path`` (module docstring).

    Topics left None are found by type when the bag has one topic of it (``"none"`` turns an
    optional one off): ``odom`` (or ``tf`` = ``(WORLD, BODY)`` frames), ``cmd``, ``imu``,
    ``map_topic`` (GridMap) or ``cloud`` (PointCloud2), or ``terrain`` (a map given instead).
    ``feet``: tf frames of the feet, in the robot's foot order. The map is brought to
    ``resolution`` (default the robot's): a grid map resampled (``costmodel.core.resample``), clouds
    binned at it. ``total`` is told the number of messages to read, ``progress`` each one read.
    Errors name the topic or field at fault.
    """
    bag = bag_path(path)
    resolution = float(robot.resolution if resolution is None else resolution)
    if "angle" in robot.cost_methods and not feet:
        raise TerrexError(f"robot {robot.name!r} has the angle cost, which needs foot positions: give the feet's "
                          f"tf frames with --feet, in the robot's foot order (e.g. FL,FR,RL,RR)")
    if tf is not None and odom is not None:
        raise TerrexError("give --odom or --tf for the trajectory, not both")
    with open_bag(bag) as reader:
        topics = topics_of(reader)
        tf_topics = [t.name for t in topics if t.msgtype in types.TF_TYPES]
        if tf is None:
            odom = choose_topic(topics, odom, [types.ODOMETRY], "--odom", what="the trajectory")
            if odom is None:
                hint = " or --tf WORLD,BODY" if tf_topics else ""
                raise FormatError(f"{bag}: no {types.ODOMETRY} topic for the trajectory (topics: "
                                  f"{_names(topics)}); pass --odom TOPIC{hint}")
        elif not tf_topics:
            raise FormatError(f"{bag}: --tf needs tf messages, the bag has no {types.TF_TYPES[0]} topic")
        cmd = choose_topic(topics, cmd, [types.TWIST, types.TWIST_STAMPED], "--cmd", what="the commanded speed")
        if cmd is None and "velocity" in robot.cost_methods:
            raise FormatError(f"{bag}: robot {robot.name!r} has the velocity cost, which needs the commanded speed: "
                              f"the bag has no {types.TWIST} or {types.TWIST_STAMPED} topic (topics: "
                              f"{_names(topics)}); pass --cmd TOPIC")
        imu_named = imu is not None
        imu = choose_topic(topics, imu, [types.IMU], "--imu", what="the attitude")
        map_topic, cloud = _map_topics(topics, map_topic, cloud, terrain is not None, bag)
        first = [name for name in (odom, cmd, imu) if name] + tf_topics
        if total is not None:
            total(sum(t.count for t in topics if t.name in first + [map_topic, cloud]))
        signals = read_signals(reader, odom, tf, cmd, imu, imu_named, tf_topics, progress, str(bag))
        if terrain is None and map_topic is not None:
            terrain = _gridmap(reader, map_topic, resolution, progress)
        elif terrain is None:
            terrain = _clouds(reader, cloud, signals, resolution, ignore_frames, progress)
        elif not same_grid(terrain.resolution, resolution):
            terrain = resample(terrain, resolution)
    used = {"trajectory": odom or f"tf:{tf[0]}->{tf[1]}", "cmd": cmd, "imu": imu if signals.imu else None,
            "map": map_topic, "cloud": cloud}
    return runs_from_signals(bag, robot, signals, terrain, used, tf, feet, area, ignore_frames)


def _names(topics: list[Topic]) -> str:
    return ", ".join(f"{t.name} ({t.msgtype})" for t in topics) or "none"


def _map_topics(topics: list[Topic], map_topic: str | None, cloud: str | None, have_map: bool,
                bag: Path) -> tuple[str | None, str | None]:
    """``(grid map topic, cloud topic)``: at most one of them; a grid map before clouds."""
    if have_map:
        return None, None
    if map_topic is not None and cloud is not None:
        raise TerrexError("give --map or --cloud, not both")
    if cloud is None:
        found = choose_topic(topics, map_topic, [types.GRIDMAP], "--map", what="the map")
        if found is not None or map_topic is not None:
            if found is None:
                raise TerrexError("--map none leaves no map: give --cloud TOPIC or --map-file MAP")
            return found, None
    found = choose_topic(topics, cloud, [types.POINTCLOUD2], "--cloud", what="the map")
    if found is None:
        raise FormatError(f"{bag}: no map: the bag has no {types.GRIDMAP} or {types.POINTCLOUD2} topic "
                          f"(topics: {_names(topics)}); pass --map-file MAP")
    return None, found


# --- maps ------------------------------------------------------------------------------------

def _gridmap(reader: Any, topic: str, resolution: float, progress: Progress | None) -> TerrainMap:
    """The last GridMap of ``topic`` (only that one is deserialised), at ``resolution``."""
    last = None
    connections = [c for c in reader.connections if c.topic == topic]
    try:
        for connection, _, raw in reader.messages(connections=connections):
            last = (connection, raw)
            if progress is not None:
                progress(1)
        if last is None:
            raise FormatError(f"{topic}: the grid_map topic holds no message")
        message = message_to_dict(reader.deserialize(last[1], last[0].msgtype))
    except TerrexError:
        raise
    except Exception as exc:  # noqa: BLE001 - a truncated or corrupt message
        raise FormatError(f"{topic}: unreadable grid_map message ({type(exc).__name__}: {exc})") from None
    info = message.get("info", {})
    res = float(info.get("resolution") or 0)
    if res > 0:
        check_map_cells(float(info.get("length_y", 0)) / res, float(info.get("length_x", 0)) / res,
                        f"{topic}: grid_map info.length_y x info.length_x")
    try:
        terrain = gridmap_from_json(message)
    except TerrexError as exc:
        raise type(exc)(f"{topic}: {exc}") from None
    if same_grid(terrain.resolution, resolution):
        return terrain
    return resample(terrain, resolution)


def _clouds(reader: Any, topic: str, signals: Signals, resolution: float, ignore_frames: bool,
            progress: Progress | None) -> TerrainMap:
    """Every cloud of ``topic``, moved into the trajectory's frame (tf), binned together."""
    world = signals.frame     # "" (odometry without a frame_id): the clouds are taken as they are
    gathered = CloudAccumulator(resolution, topic)
    unplaced: list[str] = []

    def handle(_: str, record_ns: int, message: Any) -> None:
        points = cloud_points(message, topic)
        frame = message.header.frame_id.lstrip("/")
        if points.shape[0] and world and frame and frame != world and not ignore_frames:
            if not signals.tf.connects(world, frame):
                raise FormatError(f"{topic}: the cloud is in frame {frame!r}, the trajectory in {world!r}, and the "
                                  f"bag's tf does not connect them (pass --ignore-frames if they coincide)")
            offset, rotation, ok = signals.tf.lookup(world, frame, np.array([header_stamp(message, record_ns)]),
                                                     int(GAP_S * NS))
            if not ok[0]:
                unplaced.append(frame)
                return
            points[:, :3] = rotation.apply(points[:, :3]) + offset
        gathered.add(points)

    read_messages(reader, [topic], handle, progress=progress, where=topic)
    if gathered.clouds == 0 and unplaced:
        raise FormatError(f"{topic}: no cloud could be placed in frame {world!r}: tf from {unplaced[0]!r} "
                          f"has no value at the clouds' stamps")
    return gathered.map(world or "map")


