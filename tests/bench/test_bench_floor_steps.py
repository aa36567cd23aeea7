"""bench/floor_steps.py reads the simulator's own speed factor: its parts multiply to
``TerrainResponse.speed_factors`` at every pose, a map holding the true surface gives the true
response, and the instant cost spans free running to a stall."""

from __future__ import annotations

from types import SimpleNamespace

import numpy as np
import pytest

from bench import floor_steps
from costmodel.core.costs import adjust
from costmodel.core.terrain_map import TerrainMap
from costmodel.sim import generate_terrain
from costmodel.sim.bodies import get_body
from costmodel.sim.physics import terrain_response


@pytest.fixture(scope="module")
def terrain():
    # steps beside grass: relief, climbs, vegetation and a few stalls on one 6 m terrain
    return generate_terrain(3, areas=["steps", "grass"], size_m=6.0)


def poses(count: int, seed: int = 0):
    rng = np.random.default_rng(seed)
    return rng.uniform(0.5, 5.5, count), rng.uniform(0.5, 5.5, count), rng.uniform(-np.pi, np.pi, count)


def test_the_parts_multiply_to_the_simulators_speed_factor(terrain):
    response = terrain_response(terrain, get_body("scarab2"))
    x, y, yaw = poses(2000)
    parts = floor_steps.factor_parts(response, x, y, yaw)
    np.testing.assert_array_equal(parts["factor"], response.speed_factors(x, y, yaw))
    moving = parts["factor"] > 0
    np.testing.assert_allclose(parts["factor"][moving],
                               (parts["ground"] * parts["climb"] * parts["traction"])[moving], rtol=1e-12)
    # the terrain has both free running and stalls, so the check covers both branches
    assert moving.any() and (~moving).any()


def test_a_map_of_the_true_surface_gives_the_true_response(terrain):
    layers = {name: terrain.map.layer(name) for name in terrain.map.channels}
    layers["elevation"] = terrain.top.astype(np.float32)   # what a noise-free depth sensor's maximum sees
    run = SimpleNamespace(map=TerrainMap(layers, resolution=terrain.map.resolution))
    seen, true = floor_steps.observed_response(terrain, run), terrain_response(terrain, get_body("scarab2"))
    for field in ("ground_factor", "grad_x", "grad_y", "foot_slope2", "friction"):
        np.testing.assert_allclose(getattr(seen, field), getattr(true, field), atol=1e-5)


def test_the_instant_cost_runs_from_free_running_to_a_stall():
    cost = floor_steps.instant_cost(np.array([1.5, 1.0, 0.25, 0.0]))
    np.testing.assert_allclose(cost, adjust(np.array([1.0, 1.0, 4.0, floor_steps.STALL_RAW])))
