"""One robot roll-out: the map it saw, the trajectory it drove, and the per-pose costs.

Every run is finite wherever it is built (a run file read, a bag imported, a simulation):
times, positions, attitudes, commands and feet are finite numbers, positions within
:data:`MAX_ABS_POSITION` of the origin (farther, a map cell index would overflow), each
cost is finite in float32 or NaN (unknown: the velocity cost where no speed was commanded), ``c_max``
positive and finite, and the text fields bounded (``costmodel.core.text``). docs/formats.md
lists the rules.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from costmodel.core.errors import FormatError
from costmodel.core.terrain_map import TerrainMap
from costmodel.core.text import MAX_LABEL, MAX_NAME, MAX_TEXT, check_text

# Cost methods of the thesis (Eq. 6-10) and the traversability label (costmodel.core.traversability:
# 1 not traversable, 0 traversable, NaN unlabelled; not adjusted by Eq. 9); docs/formats.md documents each.
COST_METHODS = ("velocity", "slope", "difference", "angle", "traversable")
# Pose rate of Terrex's run files (simulated and imported). The difference cost (Eq. 8)
# compares subsequent poses, so runs of one robot must share a rate to be comparable.
POSE_RATE_HZ = 10.0
# The per-pose arrays of a Trajectory, in the order run files store them.
TRAJECTORY_FIELDS = ("t", "x", "y", "z", "roll", "pitch", "yaw", "v_cmd")
# c_max of Eq. 9: every adjusted cost lies below it (runs, models' outputs, a costmap's lethal cost).
C_MAX = 10.0
# metres: the farthest a pose may be from the world origin (maps' origins have the same bound)
MAX_ABS_POSITION = 1e9
POSITION_FIELDS = ("x", "y", "z")
# the largest cost magnitude: float32's (training and costmaps hold costs as float32: a larger
# cost, finite in a run file's float64, would become infinite there)
MAX_COST = float(np.finfo(np.float32).max)


def _first_bad(values: np.ndarray, bad: np.ndarray) -> str:
    """The first value where ``bad`` holds, and where (pose k, or the index into ``[N, F, 3]``)."""
    index = tuple(int(i) for i in np.unravel_index(int(np.argmax(bad)), bad.shape))
    return f"{float(values[index])} at {f'pose {index[0]}' if len(index) == 1 else f'index {index}'}"


def check_finite(values: np.ndarray, what: str, *, limit: float | None = None, nan: bool = False) -> None:
    """Refuse (FormatError naming ``what`` and the first offender) values that are infinite,
    NaN (unless ``nan``), or beyond ``±limit``."""
    with np.errstate(invalid="ignore"):
        bad = ~np.isfinite(values) if limit is None else ~(np.abs(values) <= limit)
    if nan:
        bad &= ~np.isnan(values)
    if bad.any():
        rule = "finite" if limit is None else f"finite and within ±{limit:g}"
        raise FormatError(f"{what} must be {rule}{' (or NaN)' if nan else ''}: {_first_bad(values, bad)}")


@dataclass
class Trajectory:
    """Poses of one roll-out, ``N`` of them, in the map's world frame.

    ``t`` in seconds (strictly increasing), ``x, y, z`` in metres, ``roll, pitch, yaw`` in
    radians (ZYX Euler angles of the body), ``v_cmd`` the commanded forward speed in m/s, and
    for legged robots ``feet``: ``[N, F, 3]`` foot positions in metres (order: see the robot).
    """

    t: np.ndarray
    x: np.ndarray
    y: np.ndarray
    z: np.ndarray
    roll: np.ndarray
    pitch: np.ndarray
    yaw: np.ndarray
    v_cmd: np.ndarray
    feet: np.ndarray | None = None

    def __post_init__(self) -> None:
        for name in TRAJECTORY_FIELDS:
            setattr(self, name, np.ascontiguousarray(getattr(self, name), dtype=np.float64))
        n = self.t.shape
        for name in TRAJECTORY_FIELDS:
            if getattr(self, name).ndim != 1 or getattr(self, name).shape != n:
                raise FormatError(f"trajectory field {name!r} must be 1-D with {n[0]} values")
            check_finite(getattr(self, name), f"trajectory field {name!r}",
                         limit=MAX_ABS_POSITION if name in POSITION_FIELDS else None)
        if self.feet is not None:
            self.feet = np.ascontiguousarray(self.feet, dtype=np.float64)
            if self.feet.ndim != 3 or self.feet.shape[0] != n[0] or self.feet.shape[2] != 3:
                raise FormatError(f"trajectory feet must be [N, F, 3] with N = {n[0]}, got {self.feet.shape}")
            check_finite(self.feet, "trajectory feet", limit=MAX_ABS_POSITION)

    def __len__(self) -> int:
        return int(self.t.shape[0])


@dataclass
class Run:
    """A run file's content (SPEC §3): costs are already adjusted by Eq. 9 with ``c_max``."""

    robot: str
    area: str
    source: str
    map: TerrainMap
    trajectory: Trajectory
    costs: dict[str, np.ndarray] = field(default_factory=dict)
    c_max: float = C_MAX

    def __post_init__(self) -> None:
        check_text(self.robot, "robot", MAX_NAME, min_length=1)
        check_text(self.area, "area", MAX_LABEL)
        check_text(self.source, "source", MAX_TEXT)
        if not (isinstance(self.c_max, (int, float, np.floating)) and 0 < self.c_max < math.inf):
            raise FormatError(f"c_max must be a positive finite number, got {self.c_max!r}")
        for method, values in list(self.costs.items()):
            if method not in COST_METHODS:
                raise FormatError(f"unknown cost method {method!r} (known: {', '.join(COST_METHODS)})")
            values = np.ascontiguousarray(values, dtype=np.float64)
            if values.shape != (len(self.trajectory),):
                raise FormatError(f"cost {method!r} has shape {values.shape}, expected ({len(self.trajectory)},)")
            check_finite(values, f"cost {method!r}", limit=MAX_COST, nan=True)
            self.costs[method] = values

    def cost(self, method: str) -> np.ndarray:
        """Per-pose costs of ``method``; a clear error when the run does not have it."""
        try:
            return self.costs[method]
        except KeyError:
            raise FormatError(f"run has no cost {method!r} (it has: {', '.join(self.costs)})") from None

    def pose_cells(self) -> tuple[np.ndarray, np.ndarray]:
        """``(rows, cols)`` of the map cell under each pose."""
        return self.map.world_to_cell(self.trajectory.x, self.trajectory.y)
