"""A synthetic run whose cost is a known function of its window (what training tests learn)."""

from __future__ import annotations

import numpy as np
from scipy import ndimage

from costmodel.core.run import Run, Trajectory
from costmodel.core.terrain_map import TerrainMap

RESOLUTION = 0.075


def synthetic_run(seed: int, robot: str = "scarab2", size: int = 64, poses: int = 400) -> Run:
    """A run whose cost is a known function of its window: 1 + 2·(mean slope) + (mean a)/50,
    over a rough height field with a step and colour patches, driven as a random walk."""
    rng = np.random.default_rng(seed)
    z = ndimage.gaussian_filter(rng.normal(size=(size, size)), 3) * 1.5
    z += np.where(np.arange(size)[None, :] > size * rng.uniform(0.3, 0.7), 0.15, 0.0)
    z = (z + rng.uniform(-5, 5)).astype(np.float32)
    a = (ndimage.gaussian_filter(rng.normal(size=(size, size)), 5) * 300).astype(np.float32)
    b = (ndimage.gaussian_filter(rng.normal(size=(size, size)), 5) * 300).astype(np.float32)
    layers = {"elevation": z, "a": a, "b": b} if robot == "scarab2" else {"elevation": z}
    terrain = TerrainMap(layers, RESOLUTION)
    heading = np.cumsum(rng.normal(0, 0.2, poses))
    x, y = np.empty(poses), np.empty(poses)
    x[0], y[0] = rng.uniform(1.0, size * RESOLUTION - 1.0, 2)
    low, high = 0.15, size * RESOLUTION - 0.15
    for k in range(1, poses):
        nx, ny = x[k - 1] + 0.03 * np.cos(heading[k]), y[k - 1] + 0.03 * np.sin(heading[k])
        if not (low < nx < high and low < ny < high):
            heading[k:] += np.pi
            nx, ny = x[k - 1], y[k - 1]
        x[k], y[k] = nx, ny
    gy, gx = np.gradient(z, RESOLUTION)
    slope = ndimage.uniform_filter(np.hypot(gx, gy), 5)
    colour = ndimage.uniform_filter(a, 5) / 50.0
    rows, cols = terrain.world_to_cell(x, y)
    cost = 1.0 + 2.0 * slope[rows, cols] + np.clip(colour[rows, cols], 0.0, 3.0) + rng.normal(0, 0.05, poses)
    cost = 10.0 * np.tanh(np.maximum(cost, 1.0) / 10.0)
    zeros = np.zeros(poses)
    trajectory = Trajectory(np.arange(poses) / 10.0, x, y, zeros, zeros, zeros, heading, np.full(poses, 0.3))
    return Run(robot, "synthetic", f"synthetic:{seed}", terrain, trajectory, {"velocity": cost, "slope": cost + 1})
