"""Simulated runs on generated terrain (made once per robot, seed and duration), hand-made simulator terrain."""

from __future__ import annotations

from functools import lru_cache

import numpy as np

from costmodel.core.run import Run
from costmodel.core.terrain_map import TerrainMap
from costmodel.sim import generate_terrain, simulate_run
from costmodel.sim.terrain import SimTerrain


@lru_cache(maxsize=None)
def sim_run(robot: str = "scarab2", seed: int = 3, duration_s: float = 20.0) -> Run:
    return simulate_run(generate_terrain(seed, size_m=8.0), robot, seed, duration_s=duration_s)


def uniform_terrain(ground: np.ndarray, *, vegetation: float = 0.0, softness: float = 0.0,
                    friction: float = 0.7) -> SimTerrain:
    """A hand-made terrain with the given ground and uniform hidden properties."""
    shape = ground.shape
    return SimTerrain(
        map=TerrainMap({"elevation": ground, "a": np.zeros(shape), "b": np.zeros(shape)}, resolution=0.075),
        softness=np.full(shape, softness, np.float32), vegetation=np.full(shape, vegetation, np.float32),
        friction=np.full(shape, friction, np.float32), area_id=np.zeros(shape, np.int8),
        patch=np.zeros(shape, np.int16), patch_areas=("hall",), seed=0, areas=("hall",),
        size_m=shape[0] * 0.075)
