"""What the robots' sensors report: the observed map and noisy proprioception.

Exteroception builds the map the way the thesis's mapping does: each cell holds the maximal
observed elevation, so vegetation shows up by its top, not by the ground beneath; scarab2's
RGB-D camera also gives Lab ``a, b``. Depth noise of the RealSense D435 grows with the square
of the range (here the distance of the cell from the nearest pose of the run); Spot's Ouster
lidar has a range-independent error. Proprioception (odometry, IMU attitude, leg kinematics)
adds white noise to every pose and foot position.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy import ndimage

from costmodel.core.robots import get_robot
from costmodel.core.run import Trajectory
from costmodel.sim.terrain import SimTerrain
from costmodel.core.terrain_map import TerrainMap


@dataclass(frozen=True)
class Sensors:
    """Noise of one robot's sensors (standard deviations; m, Lab units, degrees)."""

    depth_noise: float            # at zero range
    depth_noise_per_m2: float     # growth with range squared
    depth_noise_max: float
    colour_noise: float
    colour_noise_per_m: float
    colour_noise_max: float
    position_noise: float
    height_noise: float
    attitude_noise_deg: float
    yaw_noise_deg: float
    foot_noise: float


SENSORS: dict[str, Sensors] = {
    "scarab2": Sensors(depth_noise=0.005, depth_noise_per_m2=0.002, depth_noise_max=0.03,
                       colour_noise=1.0, colour_noise_per_m=0.3, colour_noise_max=3.0,
                       position_noise=0.003, height_noise=0.005, attitude_noise_deg=0.3,
                       yaw_noise_deg=0.2, foot_noise=0.005),
    "spot": Sensors(depth_noise=0.01, depth_noise_per_m2=0.0, depth_noise_max=0.01,
                    colour_noise=0.0, colour_noise_per_m=0.0, colour_noise_max=0.0,
                    position_noise=0.003, height_noise=0.005, attitude_noise_deg=0.1,
                    yaw_noise_deg=0.2, foot_noise=0.005),
}


def observe_map(terrain: SimTerrain, robot: str, x: np.ndarray, y: np.ndarray,
                rng: np.random.Generator) -> TerrainMap:
    """The map robot ``robot`` built while driving through poses ``(x, y)``: its channels only."""
    sensors = SENSORS[robot]
    res = terrain.map.resolution
    rows, cols = terrain.map.world_to_cell(x, y)
    inside = terrain.map.contains_cell(rows, cols)
    unvisited = np.ones(terrain.map.shape, dtype=bool)
    unvisited[rows[inside], cols[inside]] = False
    range_m = ndimage.distance_transform_edt(unvisited) * res
    layers: dict[str, np.ndarray] = {}
    for channel in get_robot(robot).channels:
        if channel == "elevation":
            sigma = np.minimum(sensors.depth_noise + sensors.depth_noise_per_m2 * range_m ** 2,
                               sensors.depth_noise_max)
            truth = terrain.top
        else:
            sigma = np.minimum(sensors.colour_noise + sensors.colour_noise_per_m * range_m,
                               sensors.colour_noise_max)
            truth = terrain.map.layer(channel)
        layers[channel] = (truth + sigma * rng.standard_normal(truth.shape)).astype(np.float32)
    return TerrainMap(layers, resolution=res, origin_x=terrain.map.origin_x, origin_y=terrain.map.origin_y,
                      frame=terrain.map.frame)


def proprioception(robot: str, t: np.ndarray, v_cmd: np.ndarray, x: np.ndarray, y: np.ndarray, z: np.ndarray,
                   roll: np.ndarray, pitch: np.ndarray, yaw: np.ndarray, feet: np.ndarray | None,
                   rng: np.random.Generator) -> Trajectory:
    """The trajectory the robot's state estimation reports: the true pose plus sensor noise
    (``t`` and the command ``v_cmd`` are exact; ``feet`` None: a trajectory without feet)."""
    s = SENSORS[robot]

    def noisy(values: np.ndarray, sigma: float) -> np.ndarray:
        return values + sigma * rng.standard_normal(values.shape)

    att = np.radians(s.attitude_noise_deg)
    return Trajectory(t=t, x=noisy(x, s.position_noise), y=noisy(y, s.position_noise), z=noisy(z, s.height_noise),
                      roll=noisy(roll, att), pitch=noisy(pitch, att),
                      yaw=(noisy(yaw, np.radians(s.yaw_noise_deg)) + np.pi) % (2 * np.pi) - np.pi,
                      v_cmd=v_cmd, feet=None if feet is None else noisy(feet, s.foot_noise))
