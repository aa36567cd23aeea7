"""The first pass over a bag: the trajectory (odometry), the commanded speed, the IMU's attitude
and the tf tree, as time series (``costmodel.ros.bags.series``) that the runs are cut from."""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np

from costmodel.core.errors import FormatError
from costmodel.ros.bags.reader import Progress, header_stamp, read_messages
from costmodel.ros.bags.series import PoseSeries, TfTree


@dataclass(frozen=True)
class Signals:
    """Everything read from the bag's first pass (``frame``: the trajectory's, "" when unnamed)."""

    trajectory: PoseSeries | None
    frame: str
    commands: tuple[np.ndarray, np.ndarray] | None
    imu: PoseSeries | None
    tf: TfTree


def read_signals(reader: Any, odom: str | None, tf: tuple[str, str] | None, cmd: str | None, imu: str | None,
                 imu_named: bool, tf_topics: list[str], progress: Progress | None, where: str) -> Signals:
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
    return Signals(trajectory, frame, command_series, imu_series, tree)


def _xyz(vector: Any) -> tuple[float, float, float]:
    return float(vector.x), float(vector.y), float(vector.z)


def _xyzw(quat: Any) -> tuple[float, float, float, float]:
    return float(quat.x), float(quat.y), float(quat.z), float(quat.w)
