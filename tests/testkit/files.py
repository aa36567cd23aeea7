"""Small hand-made maps and runs for the file-format tests, and reading back what a command wrote."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np

from costmodel import Run, TerrainMap, Trajectory
from costmodel.core.budget import check_output_values
from costmodel.io.npyfile import read_npy


def make_map(h=12, w=20):
    rng = np.random.default_rng(0)
    elevation = rng.normal(size=(h, w)).astype(np.float32)
    elevation[0, 0] = np.nan
    return TerrainMap({"elevation": elevation, "a": np.ones((h, w)), "b": np.zeros((h, w))},
                      0.075, origin_x=-1.0, origin_y=2.0, frame="odom")

def make_run(n=30, feet=True):
    t = np.arange(n) * 0.1
    zeros = np.zeros(n)
    traj = Trajectory(t=t, x=0.05 * t, y=zeros + 2.3, z=zeros, roll=zeros, pitch=zeros, yaw=zeros,
                      v_cmd=np.full(n, 0.2), feet=np.zeros((n, 4, 3)) if feet else None)
    return Run("spot", "hall", "test", make_map(), traj, {"angle": np.ones(n)}, 10.0)


def read_costmap_npy(path: Path) -> np.ndarray:
    """A costmap .npy a command wrote, read as outside input is (``costmodel.io.npyfile``: its
    header checked, within the output budget, before the data)."""
    return read_npy(path, lambda shape: check_output_values(math.prod(shape), str(path)))
