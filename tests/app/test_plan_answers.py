"""The plan answer's JSON, written straight from the arrays (app/service/plan_answers.py), is
what the planner's own ``WorldPath.to_dict`` says: every pose, any frame name, no pose at all."""

from __future__ import annotations

import json

import numpy as np
import pytest

from app.service.plan_answers import finite_or_none, poses_json
from planner import GridGeometry, plan_world


@pytest.mark.parametrize("frame", ["map", 'odom "%s" 100%'])
def test_poses_json_is_the_paths_to_dict(frame):
    rng = np.random.default_rng(0)
    costs = (1.0 + rng.random((40, 30))).astype(np.float32)
    world = plan_world(costs, GridGeometry(0.1, -1.25, 3.5, frame=frame), (-1.2, 3.6), (1.6, 7.3))
    assert len(world.xy) > 20
    assert json.loads(poses_json(world)) == world.to_dict()


def test_poses_json_without_poses():
    costs = np.ones((5, 5), dtype=np.float32)
    costs[:, 2] = np.inf  # a wall: no path
    world = plan_world(costs, GridGeometry(1.0), (0.5, 0.5), (4.5, 0.5))
    assert not world.found and len(world.xy) == 0
    assert json.loads(poses_json(world)) == world.to_dict()


def test_finite_or_none():
    assert finite_or_none(np.array([1.5, 2.0])) == [1.5, 2.0]
    assert finite_or_none(np.array([1.5, np.inf, np.nan])) == [1.5, None, None]
