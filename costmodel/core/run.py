"""One robot roll-out: the map it saw, the trajectory it drove, and the per-pose costs."""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from costmodel.core.errors import FormatError
from costmodel.core.terrain_map import TerrainMap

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
        if self.feet is not None:
            self.feet = np.ascontiguousarray(self.feet, dtype=np.float64)
            if self.feet.ndim != 3 or self.feet.shape[0] != n[0] or self.feet.shape[2] != 3:
                raise FormatError(f"trajectory feet must be [N, F, 3] with N = {n[0]}, got {self.feet.shape}")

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
        for method, values in list(self.costs.items()):
            if method not in COST_METHODS:
                raise FormatError(f"unknown cost method {method!r} (known: {', '.join(COST_METHODS)})")
            values = np.ascontiguousarray(values, dtype=np.float64)
            if values.shape != (len(self.trajectory),):
                raise FormatError(f"cost {method!r} has shape {values.shape}, expected ({len(self.trajectory)},)")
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
