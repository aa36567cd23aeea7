"""The plan answer's JSON, written straight from the arrays (app/service/plan_answers.py), is
what the planner's own ``WorldPath.to_dict`` says: every pose, any frame name, no pose at all."""

from __future__ import annotations

import json

import numpy as np
import pytest

from app.service.plan_answers import poses_json, to_json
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


def test_to_json_writes_arrays_as_python_reads_them():
    values = np.array([1.5, 0.1 + 0.2, 1e-7, 12345678.9, np.float32(1.1), np.inf, -np.inf, np.nan])
    assert to_json({"costs": values, "cells": np.arange(6, dtype=np.int64).reshape(3, 2)}) == (
        b'{"costs":[1.5,0.30000000000000004,1e-7,12345678.9,1.100000023841858,null,null,null],'
        b'"cells":[[0,1],[2,3],[4,5]]}')
    assert json.loads(to_json(values[:5])) == values[:5].tolist()
