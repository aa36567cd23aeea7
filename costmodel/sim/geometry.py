"""Height-field and texture primitives on a grid: smooth noise, rocks, boxes, ripples, terraces.

All functions work on a local patch grid given by cell-centre coordinates ``x, y`` (metres,
``[h, w]``) and return float32 arrays of that shape; lengths are in metres.
"""

from __future__ import annotations

from collections.abc import Callable

import numpy as np
from scipy import ndimage

COARSE_SAMPLES_PER_SIGMA = 3


def smooth_noise(rng: np.random.Generator, shape: tuple[int, int], scale_m: float,
                 resolution: float) -> np.ndarray:
    """Gaussian random field with unit standard deviation and correlation length ``scale_m``.

    Long correlation lengths are filtered on a coarser grid (a few samples per ``scale_m``)
    and interpolated bilinearly: the same field statistics for a fraction of the work.
    """
    sigma = max(scale_m / resolution, 0.5)
    step = max(int(sigma // COARSE_SAMPLES_PER_SIGMA), 1)
    coarse_shape = shape if step == 1 else (shape[0] // step + 2, shape[1] // step + 2)
    field = ndimage.gaussian_filter(rng.standard_normal(coarse_shape), sigma / step, mode="reflect", truncate=3.0)
    if step > 1:
        field = _upsample(_upsample(field, step, shape[0], 0), step, shape[1], 1)
    std = field.std()
    return (field / std if std > 0 else field).astype(np.float32)


def _upsample(field: np.ndarray, step: int, length: int, axis: int) -> np.ndarray:
    """Linear interpolation along ``axis``: output sample i sits at coarse position i / step."""
    position = np.arange(length) / step
    low = np.floor(position).astype(int)
    high = np.minimum(low + 1, field.shape[axis] - 1)
    shape = [1, 1]
    shape[axis] = length
    frac = (position - low).reshape(shape)
    return np.take(field, low, axis=axis) * (1.0 - frac) + np.take(field, high, axis=axis) * frac


def ripples(rng: np.random.Generator, x: np.ndarray, y: np.ndarray, wavelength_m: float,
            amplitude_m: float, resolution: float) -> np.ndarray:
    """Wind ripples of sand: crests across a random wind direction, bent and faded by noise.

    The profile is asymmetric (a gentle windward side, a steeper lee side) as on real dunes.
    """
    direction = rng.uniform(0.0, np.pi)
    along = x * np.cos(direction) + y * np.sin(direction)
    bend = 0.6 * wavelength_m * smooth_noise(rng, x.shape, 4.0 * wavelength_m, resolution)
    phase = (along + bend) / wavelength_m
    saw = phase - np.floor(phase)                      # 0..1 across one ripple
    profile = np.where(saw < 0.7, saw / 0.7, (1.0 - saw) / 0.3) - 0.5
    fade = 0.6 + 0.4 * np.tanh(smooth_noise(rng, x.shape, 2.0, resolution))
    return (amplitude_m * 2.0 * profile * fade).astype(np.float32)


SurfaceOf = Callable[[np.ndarray, np.ndarray], np.ndarray]


def _scatter(rng: np.random.Generator, x: np.ndarray, y: np.ndarray, density_per_m2: float,
             draw: Callable[[np.random.Generator], tuple[float, SurfaceOf]]) -> tuple[np.ndarray, np.ndarray]:
    """Objects at uniformly random centres (a Poisson count): ``(height, object index or -1)``.

    ``draw(rng)`` gives one object's reach (m) and its surface height as a function of the
    offsets ``dx, dy`` from its centre; where objects overlap the higher surface wins.
    """
    height = np.zeros(x.shape, dtype=np.float32)
    index = np.full(x.shape, -1, dtype=np.int32)
    x0, y0 = float(x[0, 0]), float(y[0, 0])
    res = float(x[0, 1] - x[0, 0]) if x.shape[1] > 1 else 1.0
    count = rng.poisson(density_per_m2 * x.size * res * res)
    for k in range(count):
        cx = rng.uniform(x0, x0 + x.shape[1] * res)
        cy = rng.uniform(y0, y0 + x.shape[0] * res)
        reach, surface_of = draw(rng)
        c0 = max(int((cx - x0 - reach) / res), 0)
        c1 = min(int((cx - x0 + reach) / res) + 2, x.shape[1])
        r0 = max(int((cy - y0 - reach) / res), 0)
        r1 = min(int((cy - y0 + reach) / res) + 2, x.shape[0])
        if c0 >= c1 or r0 >= r1:
            continue
        surface = surface_of(x[r0:r1, c0:c1] - cx, y[r0:r1, c0:c1] - cy)
        window = height[r0:r1, c0:c1]
        higher = surface > window
        window[higher] = surface[higher]
        index[r0:r1, c0:c1][higher] = k
    return height, index


def rocks(rng: np.random.Generator, x: np.ndarray, y: np.ndarray, density_per_m2: float,
          radius_range_m: tuple[float, float], height_ratio: tuple[float, float]) -> tuple[np.ndarray, np.ndarray]:
    """Half-ellipsoid rocks of log-uniform sizes: ``(height, rock index or -1)`` per cell."""
    lo, hi = np.log(radius_range_m[0]), np.log(radius_range_m[1])

    def draw(rng: np.random.Generator) -> tuple[float, SurfaceOf]:
        ra = float(np.exp(rng.uniform(lo, hi)))
        rb = ra * rng.uniform(0.5, 1.0)
        top = ra * rng.uniform(*height_ratio)
        angle = rng.uniform(0.0, np.pi)

        def surface(dx: np.ndarray, dy: np.ndarray) -> np.ndarray:
            u = (dx * np.cos(angle) + dy * np.sin(angle)) / ra
            v = (-dx * np.sin(angle) + dy * np.cos(angle)) / rb
            return top * np.sqrt(np.clip(1.0 - u * u - v * v, 0.0, None))
        return ra, surface

    return _scatter(rng, x, y, density_per_m2, draw)


def boxes(rng: np.random.Generator, x: np.ndarray, y: np.ndarray, density_per_m2: float,
          side_range_m: tuple[float, float], height_range_m: tuple[float, float]) -> tuple[np.ndarray, np.ndarray]:
    """Flat-topped rotated rectangles (indoor clutter: boxes, cables, tools): ``(height, index)``."""
    def draw(rng: np.random.Generator) -> tuple[float, SurfaceOf]:
        half_a = rng.uniform(*side_range_m) / 2
        half_b = rng.uniform(side_range_m[0], 2 * half_a) / 2
        top = rng.uniform(*height_range_m)
        angle = rng.uniform(0.0, np.pi)

        def surface(dx: np.ndarray, dy: np.ndarray) -> np.ndarray:
            inside = ((np.abs(dx * np.cos(angle) + dy * np.sin(angle)) <= half_a)
                      & (np.abs(-dx * np.sin(angle) + dy * np.cos(angle)) <= half_b))
            return np.where(inside, top, 0.0)
        return float(np.hypot(half_a, half_b)), surface

    return _scatter(rng, x, y, density_per_m2, draw)


def ramp(distance_inside_m: np.ndarray, grade_deg: float, plateau_m: float, resolution: float) -> np.ndarray:
    """A hill whose flanks rise at ``grade_deg`` from the patch boundary up to a plateau."""
    raw = np.minimum(np.tan(np.radians(grade_deg)) * distance_inside_m, plateau_m)
    # Round the foot and the brow of the flanks (a few cells) as earth does.
    return ndimage.gaussian_filter(raw, 0.15 / resolution, mode="nearest").astype(np.float32)


def terraces(distance_inside_m: np.ndarray, tread_m: float, riser_m: float, levels: int) -> np.ndarray:
    """Concentric steps: each ``tread_m`` further inside the patch is one ``riser_m`` higher."""
    level = np.minimum(np.floor(distance_inside_m / tread_m), levels)
    return (riser_m * level).astype(np.float32)
