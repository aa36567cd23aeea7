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
"""

from __future__ import annotations

import os
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from costmodel.core.budget import check_map_cells, check_poses
from costmodel.core.costs import C_MAX, compute_costs, frame_speed
from costmodel.core.traversability import TRAVERSABLE
from costmodel.core.errors import FormatError, TerrexError
from costmodel.ros.gridmap import gridmap_from_json, message_to_dict
from costmodel.core.resample import resample, same_grid
from costmodel.core.robots import RobotProfile
from costmodel.ros.bags import types
from costmodel.ros.bags.clouds import CloudAccumulator, cloud_points
from costmodel.ros.bags.reader import (Progress, Topic, bag_path, choose_topic, header_stamp, open_bag, read_messages,
                                     topics_of)
from costmodel.ros.bags.series import PoseSeries, TfTree
from costmodel.core.run import POSE_RATE_HZ, Run, Trajectory
from costmodel.core.terrain_map import TerrainMap

GAP_S = 0.5          # messages further apart than this leave a gap: the run is split there
CMD_TIMEOUT_S = 1.0  # a command older than this no longer holds (v_cmd = 0), as drivers' watchdogs do
STOP_S = 2.0         # a stop lasts at least this long ...
STOP_SPEED = 0.05    # ... with no forward command and the body slower than this (m/s)
MIN_RUN_S = 2.0      # shorter pieces are dropped
_NS = 1_000_000_000


@dataclass
class BagImport:
    """What :func:`import_bag` made: the runs, the topics used, and the pieces left out
    (``{"start": s, "end": s, "reason": ...}``, seconds since the first pose)."""

    runs: list[Run]
    topics: dict[str, str | None]
    dropped: list[dict] = field(default_factory=list)
    gaps: int = 0
    stops: int = 0


@dataclass(frozen=True)
class _Signals:
    """Everything read from the bag's first pass (``frame``: the trajectory's, "" when unnamed)."""

    trajectory: PoseSeries | None
    frame: str
    commands: tuple[np.ndarray, np.ndarray] | None
    imu: PoseSeries | None
    tf: TfTree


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
        signals = _read_signals(reader, odom, tf, cmd, imu, imu_named, tf_topics, progress, str(bag))
        if terrain is None and map_topic is not None:
            terrain = _gridmap(reader, map_topic, resolution, progress)
        elif terrain is None:
            terrain = _clouds(reader, cloud, signals, resolution, ignore_frames, progress)
        elif not same_grid(terrain.resolution, resolution):
            terrain = resample(terrain, resolution)
    used = {"trajectory": odom or f"tf:{tf[0]}->{tf[1]}", "cmd": cmd, "imu": imu if signals.imu else None,
            "map": map_topic, "cloud": cloud}
    return _runs(bag, robot, signals, terrain, used, tf, feet, area, ignore_frames)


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


def _read_signals(reader: Any, odom: str | None, tf: tuple[str, str] | None, cmd: str | None, imu: str | None,
                  imu_named: bool, tf_topics: list[str], progress: Progress | None, where: str) -> _Signals:
    """The first pass over the bag. An IMU found by type (not named) that gives no orientation
    is left out: the attitude then comes from the trajectory."""
    poses: list[tuple[int, tuple, tuple]] = []
    frames: list[str] = []
    commands: list[tuple[int, float]] = []
    attitudes: list[tuple[int, tuple]] = []
    imu_orientation = [0]
    tree = TfTree()

    def handle(topic: str, record_ns: int, message: Any) -> None:
        if topic == odom:
            pose = message.pose.pose
            poses.append((header_stamp(message, record_ns), _xyz(pose.position), _xyzw(pose.orientation)))
            if not frames and message.header.frame_id:
                frames.append(message.header.frame_id.lstrip("/"))
        elif topic == cmd:
            twist = getattr(message, "twist", None)
            linear = (twist if twist is not None else message).linear
            commands.append((header_stamp(message, record_ns) if twist is not None else record_ns, float(linear.x)))
        elif topic == imu:
            # orientation_covariance[0] = -1: the IMU gives no orientation (sensor_msgs/Imu)
            if float(message.orientation_covariance[0]) != -1.0:
                imu_orientation[0] += 1
            attitudes.append((header_stamp(message, record_ns), _xyzw(message.orientation)))
        else:
            static = topic.rstrip("/").endswith("tf_static")
            for transform in message.transforms:
                tree.add(transform.header.frame_id, transform.child_frame_id,
                         header_stamp(transform, record_ns), _xyz(transform.transform.translation),
                         _xyzw(transform.transform.rotation), static=static)

    read_messages(reader, [name for name in (odom, cmd, imu) if name] + tf_topics, handle,
                  progress=progress, where=where)
    trajectory = None
    if odom is not None:
        if not poses:
            raise FormatError(f"{odom}: the odometry topic holds no message")
        stamps, positions, quats = zip(*poses)
        trajectory = PoseSeries.from_samples(odom, stamps, positions, quats)
    elif tf[0].lstrip("/") not in tree.frames or tf[1].lstrip("/") not in tree.frames:
        missing = tf[0] if tf[0].lstrip("/") not in tree.frames else tf[1]
        raise FormatError(f"--tf: no transform names frame {missing!r} (frames: {', '.join(sorted(tree.frames))})")
    imu_series = None
    if imu is not None and (imu_named or imu_orientation[0]):
        if not attitudes:
            raise FormatError(f"{imu}: the IMU topic holds no message")
        if imu_orientation[0] == 0:
            raise FormatError(f"{imu}: the IMU gives no orientation (orientation_covariance[0] is -1); "
                              f"pass --imu none to take the attitude from the trajectory")
        stamps, quats = zip(*attitudes)
        imu_series = PoseSeries.from_samples(imu, stamps, np.zeros((len(stamps), 3)), quats)
    command_series = None
    if cmd is not None:
        if not commands:
            raise FormatError(f"{cmd}: the command topic holds no message")
        stamps, values = (np.asarray(v) for v in zip(*sorted(commands)))
        finite = np.isfinite(values)  # a NaN or infinite command is no command (as a bad pose is no pose)
        if not finite.any():
            raise FormatError(f"{cmd}: no command with a finite linear.x")
        command_series = (stamps[finite].astype(np.int64), values[finite].astype(np.float64))
    frame = frames[0] if frames else (tf[0].lstrip("/") if tf else "")     # "": odometry without a frame_id
    return _Signals(trajectory, frame, command_series, imu_series, tree)


def _xyz(vector: Any) -> tuple[float, float, float]:
    return float(vector.x), float(vector.y), float(vector.z)


def _xyzw(quat: Any) -> tuple[float, float, float, float]:
    return float(quat.x), float(quat.y), float(quat.z), float(quat.w)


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


def _clouds(reader: Any, topic: str, signals: _Signals, resolution: float, ignore_frames: bool,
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
                                                     int(GAP_S * _NS))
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


# --- runs ------------------------------------------------------------------------------------

def _runs(bag: Path, robot: RobotProfile, signals: _Signals, terrain: TerrainMap, used: dict,
          tf_frames: tuple[str, str] | None, feet: tuple[str, ...] | None, area: str | None,
          ignore_frames: bool) -> BagImport:
    gap = int(GAP_S * _NS)
    period = int(round(_NS / POSE_RATE_HZ))
    if signals.trajectory is not None:
        first, last = int(signals.trajectory.stamps[0]), int(signals.trajectory.stamps[-1])
    else:
        span = signals.tf.span(*tf_frames)
        if span is None:
            raise FormatError(f"--tf {tf_frames[0]},{tf_frames[1]}: only static transforms link these frames")
        first, last = span
    if last <= first:
        raise FormatError(f"{used['trajectory']}: the trajectory spans no time (one message)")
    spans = f"{used['trajectory']}: the trajectory spans {(last - first) / _NS:.6g} s, at {POSE_RATE_HZ:g} Hz"
    check_poses((last - first) // period + 1, spans)
    times = first + period * np.arange((last - first) // period + 1, dtype=np.int64)

    if signals.trajectory is not None:
        valid = signals.trajectory.valid(times, gap)
        position, rotation = signals.trajectory.at(times)
    else:
        position, rotation, valid = signals.tf.lookup(tf_frames[0], tf_frames[1], times, gap)
    frame = signals.frame or terrain.frame.lstrip("/")    # odometry without a frame_id: the map's
    target = frame if ignore_frames else terrain.frame      # the frame the run's poses are in
    if terrain.frame.lstrip("/") != frame and not ignore_frames:
        if not signals.tf.connects(terrain.frame, frame):
            raise FormatError(f"the map is in frame {terrain.frame!r}, the trajectory ({used['trajectory']}) in "
                              f"{frame!r}, and the bag's tf does not connect them (pass --ignore-frames if they coincide)")
        offset, turn, ok = signals.tf.lookup(terrain.frame, frame, times, gap)
        position, rotation, valid = turn.apply(position) + offset, turn * rotation, valid & ok
    yaw, pitch, roll = rotation.as_euler("ZYX").T
    if signals.imu is not None:
        valid &= signals.imu.valid(times, gap)
        _, attitude = signals.imu.at(times)
        _, pitch, roll = attitude.as_euler("ZYX").T
    foot_positions = None
    if feet:
        foot_positions = np.empty((times.size, len(feet), 3))
        for k, foot in enumerate(feet):
            if foot.lstrip("/") not in signals.tf.frames:
                raise FormatError(f"--feet: no transform names frame {foot!r} "
                                  f"(frames: {', '.join(sorted(signals.tf.frames))})")
            foot_positions[:, k], _, ok = signals.tf.lookup(target, foot, times, gap)
            valid &= ok
    v_cmd = _held_commands(signals.commands, times)
    t = (times - first) * 1e-9

    result = BagImport(runs=[], topics=used)
    min_poses = int(round(MIN_RUN_S * POSE_RATE_HZ))
    pieces = _split(valid, t, position, v_cmd, result)
    name = area or bag.stem
    for start, stop in pieces:
        if stop - start < min_poses:
            result.dropped.append({"start": float(t[start]), "end": float(t[stop - 1]),
                                   "reason": f"shorter than {MIN_RUN_S:g} s"})
            continue
        part = slice(start, stop)
        trajectory = Trajectory(t=t[part], x=position[part, 0], y=position[part, 1], z=position[part, 2],
                                roll=roll[part], pitch=pitch[part], yaw=yaw[part], v_cmd=v_cmd[part],
                                feet=None if foot_positions is None else foot_positions[part])
        result.runs.append(Run(robot=robot.name, area=name, map=terrain, trajectory=trajectory,
                               source=f"rosbag:{bag.name};trajectory={used['trajectory']};"
                                      f"t0={times[start] / _NS:.9f};t1={times[stop - 1] / _NS:.9f}",
                               costs=compute_costs(trajectory, (*robot.cost_methods, TRAVERSABLE), C_MAX,
                                                   robot.name), c_max=C_MAX))
    if not result.runs:
        raise FormatError(f"{used['trajectory']}: no stretch of at least {MIN_RUN_S:g} s of poses between gaps "
                          f"(messages more than {GAP_S:g} s apart; {result.gaps} found) and stops "
                          f"({result.stops} found)")
    return result


def _held_commands(commands: tuple[np.ndarray, np.ndarray] | None, times: np.ndarray) -> np.ndarray:
    """The forward command in force at each time: the latest one at or before it, for at most
    ``CMD_TIMEOUT_S``; 0 (no command) otherwise."""
    if commands is None:
        return np.zeros(times.size)
    stamps, values = commands
    latest = np.searchsorted(stamps, times, side="right") - 1
    fresh = (latest >= 0) & (times - stamps[np.maximum(latest, 0)] <= int(CMD_TIMEOUT_S * _NS))
    return np.where(fresh, values[np.maximum(latest, 0)], 0.0)


def _stretches(mask: np.ndarray) -> list[tuple[int, int]]:
    """``(start, stop)`` index ranges of the runs of True in ``mask``."""
    edges = np.flatnonzero(np.diff(np.concatenate([[0], mask.astype(np.int8), [0]])))
    return list(zip(edges[::2].tolist(), edges[1::2].tolist()))


def _split(valid: np.ndarray, t: np.ndarray, position: np.ndarray, v_cmd: np.ndarray,
           result: BagImport) -> list[tuple[int, int]]:
    """The pieces between gaps (invalid poses) and stops; counts both in ``result``."""
    stop_poses = int(round(STOP_S * POSE_RATE_HZ))
    pieces = []
    stretches = _stretches(valid)
    result.gaps = max(0, len(stretches) - 1)
    for start, stop in stretches:
        part = slice(start, stop)
        speed = frame_speed(t[part], position[part, 0], position[part, 1]) if stop - start > 1 else np.zeros(1)
        moving = ~((v_cmd[part] <= 0) & (np.nan_to_num(speed, nan=0.0) < STOP_SPEED))
        keep = np.ones(stop - start, dtype=bool)
        for a, b in _stretches(~moving):
            if b - a >= stop_poses:
                keep[a:b] = False
                result.stops += 1
        pieces += [(start + a, start + b) for a, b in _stretches(keep)]
    return pieces
