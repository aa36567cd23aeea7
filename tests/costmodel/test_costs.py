import numpy as np
import pytest

from costmodel.core.costs import (C_MAX, adjust, angle_raw, compute_costs, difference_raw, slope_raw,
                             tilt_deg, velocity_raw)
from costmodel.core.run import Trajectory


def test_level_ground_costs_one():
    n = 50
    zeros = np.zeros(n)
    assert np.allclose(slope_raw(zeros, zeros), 1.0)
    assert np.allclose(difference_raw(zeros, zeros), 1.0)
    t = np.arange(n) * 0.1
    assert np.allclose(velocity_raw(t, 0.2 * t, zeros, np.full(n, 0.2)), 1.0)


def test_steady_ten_degree_tilt_costs_eleven_before_adjustment():
    n = 20
    pitch = np.full(n, np.radians(10.0))
    assert np.allclose(slope_raw(np.zeros(n), pitch), 11.0)
    assert np.allclose(slope_raw(pitch, np.zeros(n)), 11.0)
    # Steady: no change between poses.
    assert np.allclose(difference_raw(np.zeros(n), pitch), 1.0)


def test_tilt_combines_roll_and_pitch():
    r, p = np.radians(3.0), np.radians(4.0)
    expected = np.degrees(np.arccos(np.cos(r) * np.cos(p)))
    assert tilt_deg(np.array([r]), np.array([p]))[0] == pytest.approx(expected)
    assert 4.0 < expected < 5.01


def test_difference_takes_larger_axis_change():
    roll = np.radians([0.0, 2.0, 2.0, 2.5])
    pitch = np.radians([0.0, -3.0, -3.0, -3.0])
    assert np.allclose(difference_raw(roll, pitch), [4.0, 4.0, 1.0, 1.5])


def test_stuck_robot_saturates_just_under_c_max():
    n = 40
    t = np.arange(n) * 0.1
    raw = velocity_raw(t, np.zeros(n), np.zeros(n), np.full(n, 0.2))
    adjusted = adjust(raw)
    assert np.all(adjusted < C_MAX)
    assert np.all(adjusted > C_MAX - 1e-3)


def test_half_speed_costs_two():
    n = 101
    t = np.arange(n) * 0.1
    raw = velocity_raw(t, 0.1 * t, np.zeros(n), np.full(n, 0.2))
    assert np.allclose(raw, 2.0)
    assert adjust(np.array([2.0]))[0] == pytest.approx(10 * np.tanh(0.2))


def test_angle_cost_of_level_and_tilted_feet():
    level = np.array([[[0.5, 0.25, 0.0], [0.5, -0.25, 0.0], [-0.5, 0.25, 0.0], [-0.5, -0.25, 0.0]]])
    assert angle_raw(level)[0] == pytest.approx(1.0)
    tilted = level.copy()
    tilted[0, 3, 2] = 0.1  # rear-right foot raised: diagonal with front-left
    d_xy = np.hypot(1.0, 0.5)
    assert angle_raw(tilted)[0] == pytest.approx(1 + np.tan(0.1 / d_xy))


def test_compute_costs_applies_eq9_and_checks_feet():
    n = 30
    t = np.arange(n) * 0.1
    zeros = np.zeros(n)
    traj = Trajectory(t=t, x=0.2 * t, y=zeros, z=zeros, roll=zeros, pitch=np.full(n, np.radians(10)),
                      yaw=zeros, v_cmd=np.full(n, 0.2))
    costs = compute_costs(traj, ["velocity", "slope", "difference"])
    assert np.allclose(costs["slope"], 10 * np.tanh(1.1))
    assert np.allclose(costs["velocity"], 10 * np.tanh(0.1))
    with pytest.raises(Exception, match="foot positions"):
        compute_costs(traj, ["angle"])
