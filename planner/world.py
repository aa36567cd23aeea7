"""Planning between points in metres (cells ↔ world by :class:`planner.geometry.GridGeometry`) and
``nav_msgs/Path``-shaped results."""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import numpy as np

from planner.errors import PlanningError
from planner.geometry import GridGeometry
from planner.grid import as_array
from planner.objectives import visited_costs
from planner.path import PlannedPath
from planner.planning import plan
from planner.traversal import binned_values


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
    under each pose (oriented costmaps: in the heading bin of the step — grid move or OMPL
    motion — entering it, the start in the first step's; a risk plan still reports the mean costmap's values). ``cost`` is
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
               goal_xy: tuple[float, float], **plan_options: Any) -> WorldPath:
    """Plan from ``start_xy`` to ``goal_xy`` (metres, map frame) on ``costmap`` laid out by
    ``geometry``; ``plan_options`` are :func:`planner.plan`'s keywords (``sigma``, ``options``:
    a :class:`~planner.options.PlanOptions`, and its fields). ``costmap`` is ``[H, W]`` or
    oriented ``[K, H, W]``.

    The points select their cells (off the map → :class:`PlanningError`); the poses are the
    path's cell centres (grid methods) or polyline vertices (OMPL), so the first and last pose
    are the start and goal cells' centres, not the exact points given.
    """
    array = as_array(costmap)
    shape = array.shape[-2:]
    start = geometry.cell_on_map(shape, *_pair(start_xy, "start"), name="start")
    goal = geometry.cell_on_map(shape, *_pair(goal_xy, "goal"), name="goal")
    return world_path(plan(array, start, goal, **plan_options), array, geometry)


def world_path(path: PlannedPath, costmap: np.ndarray, geometry: GridGeometry) -> WorldPath:
    """``path``, planned on ``costmap`` ([H, W] or oriented [K, H, W]) laid out by ``geometry``,
    as a :class:`WorldPath` (poses, headings, the costmap's values under them)."""
    array = as_array(costmap)
    shape = array.shape[-2:]
    xy = geometry.cell_points_to_world(path.points)
    cells = np.clip(np.floor(path.points + 0.5).astype(np.int64), 0, np.array(shape) - 1)
    if array.ndim == 2:
        costs = array[cells[:, 0], cells[:, 1]].astype(np.float64)
    elif len(cells) < 2:  # no path, or a one-cell one: its cheapest bin
        costs = visited_costs(array, cells) if path.found else np.empty(0)
    else:
        # each pose in the bin of the step entering it, the start in its first step's: for a grid
        # path what cell_sum charges, for an OMPL polyline the bin of the motion arriving there
        steps = np.diff(path.points, axis=0)
        costs = binned_values(array, cells, np.concatenate([steps[:1], steps]))
    return WorldPath(path=path, geometry=geometry, xy=xy, yaw=path_yaw(xy), costs=costs)


def _pair(value, name: str) -> tuple:
    try:
        x, y = value
    except (TypeError, ValueError):
        raise PlanningError(f"{name} must be a point (x, y) in metres, got {value!r}") from None
    return x, y
