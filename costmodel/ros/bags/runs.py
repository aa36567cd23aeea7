"""Runs cut from a bag's signals: poses on the ``POSE_RATE_HZ`` grid in the map's frame, split at
gaps and stops, each with the robot's costs (``costmodel.ros.bags.experience`` documents the rules)."""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from costmodel.core.budget import check_poses
from costmodel.core.costs import C_MAX, compute_costs, frame_speed
from costmodel.core.errors import FormatError
from costmodel.core.robots import RobotProfile
from costmodel.core.run import POSE_RATE_HZ, Run, Trajectory
from costmodel.core.terrain_map import TerrainMap
from costmodel.core.traversability import TRAVERSABLE
from costmodel.ros.bags.signals import Signals

GAP_S = 0.5          # messages further apart than this leave a gap: the run is split there
CMD_TIMEOUT_S = 1.0  # a command older than this no longer holds (v_cmd = 0), as drivers' watchdogs do
STOP_S = 2.0         # a stop lasts at least this long ...
STOP_SPEED = 0.05    # ... with no forward command and the body slower than this (m/s)
MIN_RUN_S = 2.0      # shorter pieces are dropped
NS = 1_000_000_000    # nanoseconds a second (bag stamps are integer ns)


@dataclass
class BagImport:
    """What :func:`costmodel.ros.bags.import_bag` made: the runs, the topics used, and the pieces left out
    (``{"start": s, "end": s, "reason": ...}``, seconds since the first pose)."""

    runs: list[Run]
    topics: dict[str, str | None]
    dropped: list[dict] = field(default_factory=list)
    gaps: int = 0
    stops: int = 0


def runs_from_signals(bag: Path, robot: RobotProfile, signals: Signals, terrain: TerrainMap, used: dict,
                      tf_frames: tuple[str, str] | None, feet: tuple[str, ...] | None, area: str | None,
                      ignore_frames: bool) -> BagImport:
    """The runs of ``robot`` on ``terrain`` in ``signals`` (``used``: the topics they came from)."""
    gap = int(GAP_S * NS)
    period = int(round(NS / POSE_RATE_HZ))
    if signals.trajectory is not None:
        first, last = int(signals.trajectory.stamps[0]), int(signals.trajectory.stamps[-1])
    else:
        span = signals.tf.span(*tf_frames)
        if span is None:
            raise FormatError(f"--tf {tf_frames[0]},{tf_frames[1]}: only static transforms link these frames")
        first, last = span
    if last <= first:
        raise FormatError(f"{used['trajectory']}: the trajectory spans no time (one message)")
    spans = f"{used['trajectory']}: the trajectory spans {(last - first) / NS:.6g} s, at {POSE_RATE_HZ:g} Hz"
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
                                      f"t0={times[start] / NS:.9f};t1={times[stop - 1] / NS:.9f}",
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
    fresh = (latest >= 0) & (times - stamps[np.maximum(latest, 0)] <= int(CMD_TIMEOUT_S * NS))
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
