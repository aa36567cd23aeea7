"""The premise of the window symmetries (costmodel.learn.augment): the simulator's physics is
isotropic — turning or mirroring a terrain together with a pose's position and heading (the
square's group D4, on the grid exactly) leaves the speed the robot makes unchanged, and each
robot's feet are laid out mirror-symmetrically, with the mirrored foot's gait half a cycle
apart (the mirrored gait is the same gait at another phase)."""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest
import torch

from costmodel.core.robots import get_robot
from costmodel.learn.augment import GROUPS, transform_yaw
from costmodel.sim import generate_terrain
from costmodel.sim.bodies import BODIES
from costmodel.sim.physics import terrain_response


def turned(array: np.ndarray, transpose: bool, flip_x: bool, flip_y: bool) -> np.ndarray:
    """A ``[H, W]`` field (rows y, columns x) under a D4 element, in augment.transform's order."""
    out = array.T if transpose else array
    if flip_x:
        out = out[:, ::-1]
    if flip_y:
        out = out[::-1, :]
    return np.ascontiguousarray(out)


def turned_terrain(terrain, element):
    layers = {name: turned(layer, *element) for name, layer in terrain.map.layers.items()}
    return replace(terrain, map=replace(terrain.map, layers=layers),
                   **{name: turned(getattr(terrain, name), *element) for name in ("softness", "vegetation", "friction")})


def turned_poses(x, y, yaw, size_m: float, element):
    transpose, flip_x, flip_y = element
    if transpose:
        x, y = y, x
    if flip_x:
        x = size_m - x
    if flip_y:
        y = size_m - y
    return x, y, transform_yaw(torch.from_numpy(yaw), *element).numpy()


@pytest.mark.slow  # a 6 m terrain's physics fields 8 times per robot: about 1-2 s each on an idle core
@pytest.mark.parametrize("robot", ["scarab2", "spot"])
def test_the_speed_a_body_makes_is_the_same_on_a_turned_or_mirrored_terrain(robot):
    terrain = generate_terrain(5, size_m=6.0)
    body = BODIES[robot]
    rng = np.random.default_rng(0)
    x, y = rng.uniform(1.0, 5.0, 400), rng.uniform(1.0, 5.0, 400)
    yaw = rng.uniform(-np.pi, np.pi, 400)
    speed = terrain_response(terrain, body).speed_factors(x, y, yaw)
    assert speed.std() > 0.05 and (speed == 0).mean() < 0.5      # a terrain where the speed varies
    for element in GROUPS["dihedral"][1:]:
        moved = terrain_response(turned_terrain(terrain, element), body)
        np.testing.assert_allclose(moved.speed_factors(*turned_poses(x, y, yaw, 6.0, element)), speed,
                                   rtol=1e-9, atol=1e-12, err_msg=f"element {element}")


@pytest.mark.parametrize("robot", ["scarab2", "spot"])
def test_the_feet_are_mirror_symmetric_with_the_mirrored_gait_half_a_cycle_apart(robot):
    assert get_robot(robot).mirror_symmetric
    body = BODIES[robot]
    feet = np.asarray(body.feet_xy)
    phases = np.asarray(body.phase_offsets)
    for i, (fx, fy) in enumerate(feet):
        j = int(np.argmin(np.hypot(feet[:, 0] - fx, feet[:, 1] + fy)))     # the foot at the mirror image
        assert np.hypot(feet[j, 0] - fx, feet[j, 1] + fy) < 1e-9
        shift = phases[j] - phases[i]
        assert min(abs(shift - 0.5) % 1.0, abs(shift + 0.5) % 1.0) < 1e-9 or i == j
