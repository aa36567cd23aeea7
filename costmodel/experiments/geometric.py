"""The fitted linear geometric baseline: a cost from the map alone, in the robot's frame.

For each pose, the elevation is sampled (bilinear, ``scipy.ndimage.map_coordinates`` of
order 1 on the run's map; unknown cells take the elevation of the nearest known cell) on two
rectangles of the robot's frame, turned to the pose's heading: its **footprint** (the robot's
length × width, centred on the pose) and the strip **ahead** of it (the robot's width, from
the front of the footprint to :data:`AHEAD_M` beyond the pose). The features:

* ``pitch_slope``, ``roll_slope``: |rise per metre| forward and to the left of the plane
  fitted (least squares) to the footprint — the tilt the terrain imposes;
* ``roughness``: the RMS of the footprint's samples about that plane;
* ``step_up``, ``step_down``: the highest rise and the deepest drop of the strip ahead
  relative to the footprint's mean elevation — steps, bars and holes in the robot's way;
* ``slope_ahead``: |rise per metre| forward of the plane fitted to the strip ahead;
* ``roughness_ahead``: the RMS of the strip about that plane.

The baseline is ``w · features + b``, fitted by least squares on the training terrains'
poses; it never sees a test terrain. It uses the heading, which a map-frame model does not
see, so it is a fair bar for what a learned model must beat.
"""

from __future__ import annotations

import numpy as np
from scipy import ndimage

from costmodel.core.robots import get_robot
from costmodel.core.run import Run
from costmodel.core.terrain_map import ELEVATION
from costmodel.model.heading_features import fill_unknown

AHEAD_M = 1.0            # the strip ahead reaches this far in front of the pose
SAMPLE_SPACING_M = 0.05  # spacing of the elevation samples on both rectangles
FEATURES = ("pitch_slope", "roll_slope", "roughness", "step_up", "step_down", "slope_ahead", "roughness_ahead")


def _grid(along: tuple[float, float], across: float) -> tuple[np.ndarray, np.ndarray]:
    a = np.arange(along[0], along[1] + 1e-9, SAMPLE_SPACING_M)
    c = np.linspace(-across / 2, across / 2, max(2, int(round(across / SAMPLE_SPACING_M)) + 1))
    grid_a, grid_c = np.meshgrid(a, c, indexing="ij")
    return grid_a.ravel(), grid_c.ravel()


def _sample(run: Run, elevation: np.ndarray, along: np.ndarray, across: np.ndarray) -> np.ndarray:
    t = run.trajectory
    cos, sin = np.cos(t.yaw)[:, None], np.sin(t.yaw)[:, None]
    x = t.x[:, None] + cos * along - sin * across
    y = t.y[:, None] + sin * along + cos * across
    rows, cols = run.map.geometry.world_to_cell_coordinates(x, y)
    return ndimage.map_coordinates(elevation, [rows.ravel(), cols.ravel()], order=1, mode="nearest").reshape(x.shape)


def _plane(z: np.ndarray, along: np.ndarray, across: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Forward slope, left slope and RMS residual of the least-squares plane of each row of ``z``."""
    design = np.stack([along, across, np.ones_like(along)], axis=1)
    coef, *_ = np.linalg.lstsq(design, z.T, rcond=None)
    residual = z - (design @ coef).T
    return coef[0], coef[1], np.sqrt(np.mean(residual ** 2, axis=1))


def pose_features(run: Run) -> np.ndarray:
    """The features of every pose of ``run``: float64 ``[N, len(FEATURES)]`` (module docstring)."""
    length, width = get_robot(run.robot).footprint
    elevation = fill_unknown(np.asarray(run.map.layer(ELEVATION), dtype=np.float64))
    foot_a, foot_c = _grid((-length / 2, length / 2), width)
    ahead_a, ahead_c = _grid((length / 2, max(AHEAD_M, length / 2 + SAMPLE_SPACING_M)), width)
    foot = _sample(run, elevation, foot_a, foot_c)
    ahead = _sample(run, elevation, ahead_a, ahead_c)
    pitch, roll, rough = _plane(foot, foot_a, foot_c)
    slope_ahead, _, rough_ahead = _plane(ahead, ahead_a, ahead_c)
    level = foot.mean(axis=1)
    return np.stack([np.abs(pitch), np.abs(roll), rough, ahead.max(axis=1) - level, level - ahead.min(axis=1),
                     np.abs(slope_ahead), rough_ahead], axis=1)


class LinearGeometric:
    """``cost ≈ w · features + b``, least squares on training poses (:func:`pose_features`)."""

    def __init__(self, features: np.ndarray, costs: np.ndarray) -> None:
        design = np.column_stack([features, np.ones(features.shape[0])])
        self.coef, *_ = np.linalg.lstsq(design, costs.astype(np.float64), rcond=None)

    def predict(self, features: np.ndarray) -> np.ndarray:
        return features @ self.coef[:-1] + self.coef[-1]

    def record(self) -> dict:
        return {"weights": dict(zip(FEATURES, np.round(self.coef[:-1], 6).tolist())),
                "intercept": round(float(self.coef[-1]), 6)}
