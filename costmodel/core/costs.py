"""The thesis's cost methods (Eq. 6-10) and the Eq. 9 adjustment, vectorised over poses.

Each raw cost is 1 on easy terrain (level ground at the commanded speed) and grows with
difficulty; :func:`adjust` then squashes it below ``c_max`` (Eq. 9). Angles enter in degrees.
"""

from __future__ import annotations

import numpy as np

from costmodel.core.errors import TerrexError
from costmodel.core.run import C_MAX, Trajectory
from costmodel.core.traversability import TRAVERSABLE, label_rule, traversable_labels

VELOCITY_FRAME_S = 1.0
# A robot slower than this fraction of its command counts as stuck: c_v is capped at its
# inverse (50), so Eq. 9 saturates it just under c_max (9.9991) instead of rounding to c_max.
STUCK_FRACTION = 0.02


def adjust(raw: np.ndarray, c_max: float = C_MAX) -> np.ndarray:
    """Eq. 9: ``c_max * tanh(c / c_max)``; large costs saturate just under ``c_max``."""
    return c_max * np.tanh(np.asarray(raw, dtype=np.float64) / c_max)


def tilt_deg(roll: np.ndarray, pitch: np.ndarray) -> np.ndarray:
    """Body tilt from level in degrees: the angle between body z and world z (ZYX Euler)."""
    cos_tilt = np.clip(np.cos(roll) * np.cos(pitch), -1.0, 1.0)
    return np.degrees(np.arccos(cos_tilt))


def frame_speed(t: np.ndarray, x: np.ndarray, y: np.ndarray, frame_s: float = VELOCITY_FRAME_S) -> np.ndarray:
    """Horizontal speed (m/s) at each pose: the displacement between the (interpolated) poses
    ``frame_s / 2`` before and after it over that time, the frame clipped at the ends of the
    run; NaN for a run of one pose."""
    t = np.asarray(t, dtype=np.float64)
    lo = np.clip(t - frame_s / 2, t[0], t[-1])
    hi = np.clip(t + frame_s / 2, t[0], t[-1])
    dt = hi - lo
    dx = np.interp(hi, t, x) - np.interp(lo, t, x)
    dy = np.interp(hi, t, y) - np.interp(lo, t, y)
    with np.errstate(divide="ignore", invalid="ignore"):
        return np.where(dt > 0, np.hypot(dx, dy) / np.where(dt > 0, dt, 1.0), np.nan)


def velocity_raw(t: np.ndarray, x: np.ndarray, y: np.ndarray, v_cmd: np.ndarray,
                 frame_s: float = VELOCITY_FRAME_S) -> np.ndarray:
    """Eq. 6 as the thesis describes it: ``c_v = v_cmd / v``, v = d / t over a time frame.

    ``d`` is the horizontal displacement between the poses ``frame_s / 2`` before and after
    each pose (interpolated; the frame is clipped at the ends of the run), so a robot that
    slows down costs more and a stuck one explodes: c_v is capped at ``1 / STUCK_FRACTION``
    and Eq. 9 then saturates it just under ``c_max``. The thesis
    prints ``v / v_cmd``, the inverse of what it describes. A robot faster than commanded
    costs 1, not less: easy terrain is never cheaper than level ground. Poses without a
    forward command (``v_cmd <= 0``) have no velocity cost: NaN.
    """
    speed = frame_speed(t, x, y, frame_s)
    with np.errstate(divide="ignore", invalid="ignore"):
        raw = np.asarray(v_cmd, dtype=np.float64) / speed
    raw = np.clip(np.nan_to_num(raw, nan=np.inf), 1.0, 1.0 / STUCK_FRACTION)
    return np.where(np.asarray(v_cmd) > 0, raw, np.nan)


def slope_raw(roll: np.ndarray, pitch: np.ndarray) -> np.ndarray:
    """Eq. 7: ``c_s = 1 + θ``, θ the body's tilt from level in degrees."""
    return 1.0 + tilt_deg(roll, pitch)


def _wrap(angle: np.ndarray) -> np.ndarray:
    return (angle + np.pi) % (2 * np.pi) - np.pi


def difference_raw(roll: np.ndarray, pitch: np.ndarray) -> np.ndarray:
    """Eq. 8: ``c_d = 1 + γ``, γ the larger change of roll or pitch since the previous pose, degrees.

    The first pose takes the change to the second one. γ depends on the pose rate: run files
    of one robot should share it.
    """
    roll = np.asarray(roll, dtype=np.float64)
    pitch = np.asarray(pitch, dtype=np.float64)
    if roll.shape[0] < 2:
        return np.ones_like(roll)
    gamma = np.degrees(np.maximum(np.abs(_wrap(np.diff(roll))), np.abs(_wrap(np.diff(pitch)))))
    return 1.0 + np.concatenate([gamma[:1], gamma])


def angle_raw(feet: np.ndarray, diagonals: tuple[tuple[int, int], ...] = ((0, 3), (1, 2))) -> np.ndarray:
    """Eq. 10 as printed: ``1 + |tan(d_z / d_xy)|`` over two opposing (diagonal) feet.

    ``feet`` is ``[N, F, 3]``; ``diagonals`` lists the index pairs of opposing feet (default
    for the foot order front-left, front-right, rear-left, rear-right). The larger value of
    the pairs is taken: the worst-supported diagonal decides.
    """
    feet = np.asarray(feet, dtype=np.float64)
    if feet.ndim != 3 or feet.shape[2] != 3:
        raise TerrexError(f"feet must be [N, F, 3], got {feet.shape}")
    values = []
    for i, j in diagonals:
        d = feet[:, i, :] - feet[:, j, :]
        d_xy = np.hypot(d[:, 0], d[:, 1])
        values.append(1.0 + np.abs(np.tan(np.abs(d[:, 2]) / np.maximum(d_xy, 1e-9))))
    return np.max(values, axis=0)


def compute_costs(trajectory: Trajectory, methods: tuple[str, ...] | list[str],
                  c_max: float = C_MAX, robot: str = "") -> dict[str, np.ndarray]:
    """Adjusted (Eq. 9) per-pose costs of ``trajectory`` for each of ``methods``; ``traversable``
    is the label of ``robot``'s rule (``costmodel.core.traversability``), not adjusted."""
    out: dict[str, np.ndarray] = {}
    for method in methods:
        if method == TRAVERSABLE:
            out[method] = traversable_labels(trajectory, label_rule(robot))
            continue
        if method == "velocity":
            raw = velocity_raw(trajectory.t, trajectory.x, trajectory.y, trajectory.v_cmd)
        elif method == "slope":
            raw = slope_raw(trajectory.roll, trajectory.pitch)
        elif method == "difference":
            raw = difference_raw(trajectory.roll, trajectory.pitch)
        elif method == "angle":
            if trajectory.feet is None:
                raise TerrexError("the angle cost needs foot positions (/trajectory/feet)")
            raw = angle_raw(trajectory.feet)
        else:
            raise TerrexError(f"unknown cost method {method!r}")
        out[method] = adjust(raw, c_max)
    return out
