"""plan_world: metres ↔ cells in the Terrex convention and nav_msgs/Path-shaped output."""

from __future__ import annotations

import math

import numpy as np
import pytest

import planner
from planner import GridGeometry, PlanningError


def test_poses_are_cell_centres_with_yaw_along_the_path():
    costmap = np.ones((4, 6))
    geometry = GridGeometry(resolution=0.5, origin_x=10.0, origin_y=-2.0, frame="odom")
    # (10.3, -1.9) is in col 0, row 0; (12.9, -0.1) in col 5, row 3.
    result = planner.plan_world(costmap, geometry, (10.3, -1.9), (12.9, -0.1),
                                objective="cost_distance")
    assert result.found
    assert tuple(result.path.cells[0]) == (0, 0) and tuple(result.path.cells[-1]) == (3, 5)
    assert result.xy[0] == pytest.approx([10.25, -1.75])
    assert result.xy[-1] == pytest.approx([12.75, -0.25])
    step = np.diff(result.xy, axis=0)
    assert result.yaw[:-1] == pytest.approx(np.arctan2(step[:, 1], step[:, 0]))
    assert result.yaw[-1] == result.yaw[-2]
    # Every step goes right or up on this uniform map (3 diagonals + 2 axials).
    assert set(np.round(np.degrees(result.yaw)).tolist()) <= {0.0, 45.0, 90.0}
    assert result.costs.tolist() == [1.0] * len(result.xy)
    assert result.length_m == pytest.approx(0.5 * (3 * math.sqrt(2) + 2))
    message = result.to_dict()
    assert message["header"]["frame_id"] == "odom"
    assert len(message["poses"]) == len(result.xy)
    pose = message["poses"][0]["pose"]
    q = pose["orientation"]
    assert q["x"] == 0.0 and q["y"] == 0.0
    assert q["z"] ** 2 + q["w"] ** 2 == pytest.approx(1.0)
    assert 2 * math.atan2(q["z"], q["w"]) == pytest.approx(result.yaw[0])
    assert pose["position"] == {"x": pytest.approx(10.25), "y": pytest.approx(-1.75), "z": 0.0}


def test_rows_grow_with_y():
    costmap = np.ones((5, 1))
    geometry = GridGeometry(resolution=1.0)
    result = planner.plan_world(costmap, geometry, (0.5, 0.5), (0.5, 4.5))
    assert result.path.cells[:, 0].tolist() == [0, 1, 2, 3, 4]
    assert np.allclose(result.yaw, math.pi / 2)


def test_off_map_point_is_a_clear_error():
    geometry = GridGeometry(resolution=0.1, origin_x=0.0, origin_y=0.0)
    with pytest.raises(PlanningError, match=r"start \(-0.05, 0.5\) m is off the map"):
        planner.plan_world(np.ones((10, 10)), geometry, (-0.05, 0.5), (0.5, 0.5))
    with pytest.raises(PlanningError, match="goal"):
        planner.plan_world(np.ones((10, 10)), geometry, (0.5, 0.5), (0.5, 1.0))


def test_no_path_gives_empty_poses():
    costmap = np.ones((3, 3))
    costmap[:, 1] = np.nan
    result = planner.plan_world(costmap, GridGeometry(resolution=1.0), (0.5, 0.5), (2.5, 0.5))
    assert not result.found and "no path" in result.path.message
    assert result.to_dict()["poses"] == []


def test_bad_geometry_is_rejected():
    with pytest.raises(PlanningError, match="resolution"):
        GridGeometry(resolution=0.0)
    with pytest.raises(PlanningError, match="origin must be finite"):
        GridGeometry(resolution=1.0, origin_x=float("nan"))


def test_ompl_poses_are_the_polyline_vertices():
    costmap = np.ones((30, 30))
    costmap[10:20, 5:25] = np.nan
    geometry = GridGeometry(resolution=0.2, origin_x=1.0, origin_y=2.0)
    result = planner.plan_world(costmap, geometry, (1.1, 2.1), (6.9, 7.9), method="ompl:rrtstar",
                                objective="cost_distance", time_limit=0.3)
    assert result.found
    points = result.path.points
    assert result.xy == pytest.approx(np.stack([1.0 + (points[:, 1] + 0.5) * 0.2,
                                                2.0 + (points[:, 0] + 0.5) * 0.2], axis=1))
    assert len(result.to_dict()["poses"]) == len(points) == len(result.costs)
    assert np.all(result.costs == 1.0)
