"""Planning between points in metres: cells ↔ world (Terrex map convention) and
``nav_msgs/Path``-shaped results."""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from planner.errors import PlanningError
from planner.grid import as_array
from planner.objectives import visited_costs
from planner.path import GridGeometry, PlannedPath
from planner.planning import plan


def world_to_cell(geometry: GridGeometry, shape: tuple[int, int], x: float, y: float,
                  name: str = "point") -> tuple[int, int]:
    """The (row, col) of the cell holding world point (x, y) m; :class:`PlanningError` when it
    is off the map. A point on a shared cell edge belongs to the cell above / to the right."""
    try:
        x, y = float(x), float(y)
    except (TypeError, ValueError):
        raise PlanningError(f"{name} must be two numbers (x, y) in metres, got {(x, y)!r}") from None
    if not (math.isfinite(x) and math.isfinite(y)):
        raise PlanningError(f"{name} ({x}, {y}) must be finite")
    col = (x - geometry.origin_x) / geometry.resolution
    row = (y - geometry.origin_y) / geometry.resolution
    if not (0 <= row < shape[0] and 0 <= col < shape[1]):  # compared as floats: 1e308 / 0.075 is inf
        width = shape[1] * geometry.resolution
        height = shape[0] * geometry.resolution
        raise PlanningError(
            f"{name} ({x:g}, {y:g}) m is off the map, which spans x {geometry.origin_x:g}.."
            f"{geometry.origin_x + width:g} m, y {geometry.origin_y:g}..{geometry.origin_y + height:g} m")
    return math.floor(row), math.floor(col)


def cell_points_to_world(geometry: GridGeometry, points: np.ndarray) -> np.ndarray:
    """``[K, 2]`` (row, col) cell coordinates (cell centre = integer point) → ``[K, 2]`` (x, y) m."""
    points = np.asarray(points, dtype=np.float64).reshape(-1, 2)
    x = geometry.origin_x + (points[:, 1] + 0.5) * geometry.resolution
    y = geometry.origin_y + (points[:, 0] + 0.5) * geometry.resolution
    return np.stack([x, y], axis=1)


def path_yaw(xy: np.ndarray) -> np.ndarray:
    """Heading of each pose along the path (rad, atan2 of the step to the next pose); the last
    pose keeps the heading of the last step, a single pose gets 0."""
    yaw = np.zeros(len(xy))
    if len(xy) > 1:
        step = np.diff(xy, axis=0)
        yaw[:-1] = np.arctan2(step[:, 1], step[:, 0])
        yaw[-1] = yaw[-2]
    return yaw


@dataclass(frozen=True)
class WorldPath:
    """A planned path in the map frame: poses (x, y, yaw) and the grid :class:`PlannedPath` behind them.

    ``xy`` [K, 2] m: the cell centres of a grid path, or the polyline vertices of an OMPL path.
    ``yaw`` [K] rad from the path direction. ``costs`` [K]: the costmap value of the cell
    under each pose (oriented costmaps: in the heading bin of the step entering it, the start
    in the first step's; a risk plan still reports the mean costmap's values). ``cost`` is
    ``path.cost`` (objective units, not metres).
    """

    path: PlannedPath
    geometry: GridGeometry
    xy: np.ndarray
    yaw: np.ndarray
    costs: np.ndarray

    @property
    def found(self) -> bool:
        return self.path.found

    @property
    def cost(self) -> float:
        return self.path.cost

    @property
    def length_m(self) -> float:
        """Length of the polyline through the poses, metres."""
        return float(np.hypot(*np.diff(self.xy, axis=0).T).sum()) if len(self.xy) > 1 else 0.0

    def to_dict(self) -> dict:
        """``nav_msgs/Path`` as JSON (rosbridge style): header and PoseStamped poses, z = 0."""
        frame = self.geometry.frame
        poses = []
        for (x, y), yaw in zip(self.xy.tolist(), self.yaw.tolist()):
            poses.append({
                "header": {"frame_id": frame},
                "pose": {"position": {"x": x, "y": y, "z": 0.0},
                         "orientation": {"x": 0.0, "y": 0.0, "z": math.sin(yaw / 2.0),
                                         "w": math.cos(yaw / 2.0)}},
            })
        return {"header": {"frame_id": frame}, "poses": poses}


def plan_world(costmap: np.ndarray, geometry: GridGeometry, start_xy: tuple[float, float],
               goal_xy: tuple[float, float], **plan_options) -> WorldPath:
    """Plan from ``start_xy`` to ``goal_xy`` (metres, map frame) on ``costmap`` laid out by
    ``geometry``; ``plan_options`` are :func:`planner.plan`'s keyword options (``sigma`` and
    ``risk`` included). ``costmap`` is ``[H, W]`` or oriented ``[K, H, W]``.

    The points select their cells (off the map → :class:`PlanningError`); the poses are the
    path's cell centres (grid methods) or polyline vertices (OMPL), so the first and last pose
    are the start and goal cells' centres, not the exact points given.
    """
    array = as_array(costmap)
    shape = array.shape[-2:]
    start = world_to_cell(geometry, shape, *_pair(start_xy, "start"), name="start")
    goal = world_to_cell(geometry, shape, *_pair(goal_xy, "goal"), name="goal")
    path = plan(array, start, goal, **plan_options)
    xy = cell_points_to_world(geometry, path.points)
    if array.ndim == 3:  # grid paths only: OMPL refuses oriented costmaps
        costs = visited_costs(array, path.cells) if path.found else np.empty(0)
    else:
        cells = np.clip(np.floor(path.points + 0.5).astype(np.int64), 0, np.array(shape) - 1)
        costs = array[cells[:, 0], cells[:, 1]].astype(np.float64)
    return WorldPath(path=path, geometry=geometry, xy=xy, yaw=path_yaw(xy), costs=costs)


def _pair(value, name: str) -> tuple:
    try:
        x, y = value
    except (TypeError, ValueError):
        raise PlanningError(f"{name} must be a point (x, y) in metres, got {value!r}") from None
    return x, y
