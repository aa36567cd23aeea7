"""The terrain areas: what each looks like (geometry, Lab colour) and what it hides (softness,
vegetation height, friction).

Hidden properties, per cell:

* ``softness``: sinkage of a foot per unit of foot pressure, mm/kPa (0 on hard floor; dry sand
  ~0.4-0.9, i.e. a Bekker modulus k_phi of ~1100-2500 kN/m^3, the range measured for dry sands);
* ``vegetation``: height of the vegetation above the ground, m (what a leg or body must push
  through; a depth sensor sees its top);
* ``friction``: Coulomb friction coefficient between foot and ground.

Each area draws its own parameters per patch (a grass patch is short lawn or tall meadow), so
two patches of one area differ, and its Lab colour has a per-patch tint and natural spatial
variation: colour is informative, not a perfect label (hall, steps and stones are all greyish).
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from costmodel.sim.geometry import boxes, ramp, ripples, rocks, smooth_noise, terraces


@dataclass(frozen=True)
class PatchGrid:
    """The cells an area generator fills: centres ``x, y`` (m), distance to the patch edge (m)."""

    x: np.ndarray
    y: np.ndarray
    inside_m: np.ndarray
    resolution: float
    rng: np.random.Generator

    def noise(self, scale_m: float) -> np.ndarray:
        """Unit-variance smooth noise with correlation length ``scale_m`` over this grid."""
        return smooth_noise(self.rng, self.x.shape, scale_m, self.resolution)

    def full(self, value: float) -> np.ndarray:
        return np.full(self.x.shape, value, dtype=np.float32)


@dataclass(frozen=True)
class AreaFields:
    """Per-cell fields of one area over a patch grid (see the module docstring for units)."""

    height: np.ndarray
    vegetation: np.ndarray
    softness: np.ndarray
    friction: np.ndarray
    a: np.ndarray
    b: np.ndarray


@dataclass(frozen=True)
class Area:
    """One kind of terrain. ``natural`` areas blend into their neighbours over ~0.5 m and share
    the gentle ground undulation; built ones (floors, steps) have sharp edges."""

    name: str
    natural: bool
    description: str
    make: Callable[[PatchGrid], AreaFields]


def _colour(grid: PatchGrid, a0: float, b0: float, spread: float) -> tuple[np.ndarray, np.ndarray]:
    """Lab ``a, b`` around ``(a0, b0)``: a per-patch tint, a smooth variation and per-cell grain."""
    tint = grid.rng.normal(0.0, 0.6 * spread, 2)
    a = a0 + tint[0] + spread * grid.noise(1.5) + 0.8 * grid.rng.standard_normal(grid.x.shape)
    b = b0 + tint[1] + spread * grid.noise(1.5) + 0.8 * grid.rng.standard_normal(grid.x.shape)
    return a.astype(np.float32), b.astype(np.float32)


def _hard_floor(grid: PatchGrid, friction: float, a0: float, b0: float) -> AreaFields:
    a, b = _colour(grid, a0, b0, 1.5)
    return AreaFields(height=0.002 * grid.noise(1.0), vegetation=grid.full(0.0), softness=grid.full(0.0),
                      friction=grid.full(friction), a=a, b=b)


def _hall(grid: PatchGrid) -> AreaFields:
    return _hard_floor(grid, friction=0.6, a0=1.0, b0=4.0)


def _room(grid: PatchGrid) -> AreaFields:
    floor = _hard_floor(grid, friction=0.65, a0=4.0, b0=13.0)
    clutter, which = boxes(grid.rng, grid.x, grid.y, density_per_m2=0.35,
                           side_range_m=(0.08, 0.5), height_range_m=(0.02, 0.15))
    tints = grid.rng.normal(0.0, 8.0, (max(int(which.max()) + 1, 1), 2)).astype(np.float32)
    on = which >= 0
    a, b = floor.a.copy(), floor.b.copy()
    a[on] += tints[which[on], 0]
    b[on] += tints[which[on], 1]
    return AreaFields(height=floor.height + clutter, vegetation=floor.vegetation, softness=floor.softness,
                      friction=floor.friction, a=a, b=b)


def _chiffon(grid: PatchGrid) -> AreaFields:
    rng = grid.rng
    height = 0.06 * grid.noise(2.5) + ripples(rng, grid.x, grid.y, rng.uniform(0.25, 0.5),
                                              rng.uniform(0.008, 0.02), grid.resolution)
    softness = np.clip(rng.uniform(0.4, 0.9) * (1.0 + 0.3 * grid.noise(1.5)), 0.1, None)
    a, b = _colour(grid, 2.0, 28.0, 2.5)
    return AreaFields(height=height, vegetation=grid.full(0.0), softness=softness.astype(np.float32),
                      friction=grid.full(0.5), a=a, b=b)


def _stones(grid: PatchGrid) -> AreaFields:
    rng = grid.rng
    stones, which = rocks(rng, grid.x, grid.y, density_per_m2=1.2, radius_range_m=(0.04, 0.30),
                          height_ratio=(0.3, 0.8))
    a, b = _colour(grid, 3.0, 12.0, 2.0)
    tints = rng.normal((-1.0, -4.0), 3.0, (max(int(which.max()) + 1, 1), 2)).astype(np.float32)
    on = which >= 0
    a[on] += tints[which[on], 0]
    b[on] += tints[which[on], 1]
    return AreaFields(height=0.015 * grid.noise(0.2) + stones, vegetation=grid.full(0.0),
                      softness=grid.full(0.05), friction=grid.full(0.8), a=a, b=b)


def _grass(grid: PatchGrid) -> AreaFields:
    rng = grid.rng
    mean_height = rng.uniform(0.04, 0.28)
    vegetation = mean_height * (1.0 + 0.3 * grid.noise(0.3)) + 0.01 * rng.standard_normal(grid.x.shape)
    vegetation = np.clip(vegetation, 0.01, None).astype(np.float32)
    a, b = _colour(grid, -20.0, 26.0, 3.0)
    # Taller grass is lusher (greener); short lawn shows more soil.
    a -= 30.0 * (vegetation - 0.12)
    return AreaFields(height=0.03 * grid.noise(1.0), vegetation=vegetation, softness=grid.full(0.1),
                      friction=grid.full(0.45), a=a, b=b)


def _slope(grid: PatchGrid) -> AreaFields:
    rng = grid.rng
    sign = 1.0 if rng.random() < 0.7 else -1.0
    hill = ramp(grid.inside_m, rng.uniform(8.0, 25.0), rng.uniform(0.4, 1.2), grid.resolution)
    a, b = _colour(grid, 8.0, 16.0, 2.0)
    return AreaFields(height=sign * hill + 0.01 * grid.noise(0.5), vegetation=grid.full(0.0),
                      softness=grid.full(0.1), friction=grid.full(0.7), a=a, b=b)


def _steps(grid: PatchGrid) -> AreaFields:
    rng = grid.rng
    sign = 1.0 if rng.random() < 0.7 else -1.0
    stairs = terraces(grid.inside_m, rng.uniform(0.4, 1.2), rng.uniform(0.05, 0.20), int(rng.integers(2, 6)))
    a, b = _colour(grid, 0.0, 3.0, 1.5)
    return AreaFields(height=sign * stairs + 0.002 * grid.noise(1.0), vegetation=grid.full(0.0),
                      softness=grid.full(0.0), friction=grid.full(0.7), a=a, b=b)


def _boulders(grid: PatchGrid) -> AreaFields:
    # a boulder field (riprap, glacial debris): rocks of 0.3-0.9 m radius standing 0.1-0.8 m
    # (half-ellipsoids, a rock's height 0.35-0.9 of its radius), 0.35 per m^2, on gravel
    rng = grid.rng
    stones, which = rocks(rng, grid.x, grid.y, density_per_m2=0.35, radius_range_m=(0.3, 0.9),
                          height_ratio=(0.35, 0.9))
    a, b = _colour(grid, 1.0, 6.0, 2.0)
    tints = rng.normal((0.0, -2.0), 2.0, (max(int(which.max()) + 1, 1), 2)).astype(np.float32)
    on = which >= 0
    a[on] += tints[which[on], 0]
    b[on] += tints[which[on], 1]
    return AreaFields(height=0.02 * grid.noise(0.3) + stones, vegetation=grid.full(0.0),
                      softness=grid.full(0.02), friction=grid.full(0.6), a=a, b=b)


AREAS: dict[str, Area] = {area.name: area for area in (
    Area("hall", False, "hard-packed level floor, smooth, grey", _hall),
    Area("room", False, "hard-packed floor with indoor clutter (boxes, cables, 2-15 cm tall), brownish", _room),
    Area("chiffon", True, "dry sand: soft (0.4-0.9 mm/kPa), dunes and wind ripples, yellow", _chiffon),
    Area("stones", True, "gravel with rocks of 4-30 cm radius, grey-brown, each rock its own tint", _stones),
    Area("grass", True, "turf with vegetation 4-28 cm tall (per patch), green", _grass),
    Area("slope", True, "packed soil rising at 8-25 degrees to a plateau (or a hollow), brown", _slope),
    Area("steps", False, "concrete terraces with 5-20 cm risers, up or down, grey", _steps),
    Area("boulders", True, "a boulder field: rocks of 0.3-0.9 m radius standing 0.1-0.8 m, grey (opt-in)",
         _boulders),
)}
# the areas a terrain draws from by default; the opt-in ones only where asked for by name (a
# boulder field stops every simulated robot, Spot too: its 0.35 m highest obstacle), so that
# the default terrains, and every figure measured on them, stay as they were
OPT_IN_AREAS: tuple[str, ...] = ("boulders",)
AREA_NAMES: tuple[str, ...] = tuple(name for name in AREAS if name not in OPT_IN_AREAS)
ALL_AREA_NAMES: tuple[str, ...] = AREA_NAMES + OPT_IN_AREAS   # the order of SimTerrain.area_id
