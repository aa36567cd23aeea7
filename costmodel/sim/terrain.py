"""Procedural terrain: a map of patches, each of one area, with true geometry, colour and the
hidden properties the robots feel.

Layout: the map is cut into roughly 6.5 m patches (a jittered grid of seeds, Voronoi cells of
noise-warped coordinates, so boundaries wander naturally). Each patch gets an area (every
allowed area at least once when there are enough patches) and draws its own parameters.
Natural areas blend into their neighbours over ~0.5 m and share a gentle ground undulation;
built areas keep sharp edges (a floor ends, a step is a step).
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
from scipy import ndimage
from scipy.spatial import cKDTree

from costmodel.core.errors import TerrexError
from costmodel.core.robots import DEFAULT_RESOLUTION
from costmodel.sim.areas import ALL_AREA_NAMES, AREA_NAMES, AREAS, PatchGrid
from costmodel.sim.geometry import smooth_noise
from costmodel.sim.seeds import check_seed, stream
from costmodel.core.terrain_map import TerrainMap

PATCH_SIZE_M = 6.5
BLEND_M = 0.5          # width over which natural areas fade into their neighbours
UNDULATION_M = 0.05    # amplitude of the ground undulation shared by natural areas
MIN_SIZE_M = 6.0
MAX_SIZE_M = 200.0
FIELDS = ("height", "vegetation", "softness", "friction", "a", "b")


@dataclass(frozen=True)
class SimTerrain:
    """A simulated world, a square map with origin (0, 0) (the physics and the operator rely on it).

    ``map``: true, noise-free ``elevation`` (the solid ground, m; vegetation not included),
    ``a``, ``b`` (Lab colour of what a camera sees: grass tops, rocks, floor). Hidden, per cell
    ``[H, W]``: ``softness`` (mm/kPa), ``vegetation`` (m above ground), ``friction`` (-),
    ``area_id`` (index into ``area_names``) and ``patch`` (index into ``patch_areas``).
    ``generate_terrain(seed, areas=areas, size_m=size_m)`` rebuilds it (the map covers
    ``round(size_m / resolution)`` cells a side).
    """

    map: TerrainMap
    softness: np.ndarray
    vegetation: np.ndarray
    friction: np.ndarray
    area_id: np.ndarray
    patch: np.ndarray
    patch_areas: tuple[str, ...]
    seed: int
    areas: tuple[str, ...]
    size_m: float
    area_names: tuple[str, ...] = ALL_AREA_NAMES

    @property
    def ground(self) -> np.ndarray:
        """Solid ground elevation, m ``[H, W]`` (what feet stand on before sinking)."""
        return self.map.layer("elevation")

    @property
    def top(self) -> np.ndarray:
        """Highest surface: ground plus vegetation, m (what a depth sensor's maximum sees)."""
        return self.ground + self.vegetation

    def areas_at(self, rows: np.ndarray, cols: np.ndarray) -> np.ndarray:
        """Area index of cells ``(rows, cols)`` (clipped onto the map)."""
        h, w = self.map.shape
        return self.area_id[np.clip(rows, 0, h - 1), np.clip(cols, 0, w - 1)]


def check_areas(areas: Sequence[str] | None) -> tuple[str, ...]:
    """The allowed areas (the default ones, ``AREA_NAMES``, when None; an opt-in one such as
    ``boulders`` only by name), validated; a clear error names an unknown one."""
    if areas is None:
        return AREA_NAMES
    if isinstance(areas, str):
        areas = [areas]
    chosen = tuple(dict.fromkeys(str(name).strip() for name in areas))
    if not chosen:
        raise TerrexError(f"no area given (known: {', '.join(ALL_AREA_NAMES)})")
    for name in chosen:
        if name not in AREAS:
            raise TerrexError(f"unknown area {name!r} (known: {', '.join(ALL_AREA_NAMES)})")
    return chosen


def check_size(size_m: float, resolution: float) -> int:
    """Cells per side of a ``size_m`` map at ``resolution``; a clear error when out of range."""
    if not (np.isfinite(resolution) and 0.01 <= resolution <= 1.0):
        raise TerrexError(f"resolution must be between 0.01 and 1 m, got {resolution}")
    if not (np.isfinite(size_m) and MIN_SIZE_M <= size_m <= MAX_SIZE_M):
        raise TerrexError(f"map size must be between {MIN_SIZE_M:g} and {MAX_SIZE_M:g} m, got {size_m}")
    return int(round(size_m / resolution))


def _layout(rng: np.random.Generator, n: int, resolution: float, size_m: float,
            allowed: tuple[str, ...]) -> tuple[np.ndarray, tuple[str, ...]]:
    """Patch index per cell and the area of each patch."""
    side = max(2, int(round(size_m / PATCH_SIZE_M)))
    spacing = size_m / side
    centres = (np.stack(np.meshgrid(np.arange(side), np.arange(side)), -1).reshape(-1, 2) + 0.5
               + rng.uniform(-0.3, 0.3, (side * side, 2))) * spacing
    coords = (np.arange(n) + 0.5) * resolution
    x, y = np.meshgrid(coords, coords)
    warp = 0.25 * spacing
    wx = x + warp * smooth_noise(rng, (n, n), spacing / 2, resolution)
    wy = y + warp * smooth_noise(rng, (n, n), spacing / 2, resolution)
    _, nearest = cKDTree(centres).query(np.stack([wx.ravel(), wy.ravel()], axis=1))
    patch = nearest.reshape(n, n).astype(np.int16)
    order = np.resize(rng.permutation(len(allowed)), side * side)
    return patch, tuple(allowed[i] for i in rng.permutation(order))


def generate_terrain(seed: int, *, areas: Sequence[str] | None = None, size_m: float = 20.0,
                     resolution: float = DEFAULT_RESOLUTION) -> SimTerrain:
    """A square terrain ``size_m`` on a side at ``resolution`` m/cell, origin (0, 0), frame "map".

    ``areas`` restricts which areas appear (default: all of hall, room, chiffon, stones, grass,
    slope, steps; the opt-in ``boulders`` only when named). Same arguments → bit-identical arrays.
    """
    seed = check_seed(seed)
    allowed = check_areas(areas)
    n = check_size(size_m, resolution)
    patch, patch_areas = _layout(stream(seed, "terrain", "layout"), n, resolution, size_m, allowed)
    coords = ((np.arange(n) + 0.5) * resolution).astype(np.float64)
    x, y = np.meshgrid(coords, coords)

    total = {name: np.zeros((n, n), dtype=np.float64) for name in FIELDS}
    weight_sum = np.zeros((n, n), dtype=np.float64)
    natural_weight = np.zeros((n, n), dtype=np.float64)
    pad = int(np.ceil(3 * BLEND_M / resolution))
    extents = ndimage.find_objects(patch + 1, max_label=len(patch_areas))
    for k, area_name in enumerate(patch_areas):
        area = AREAS[area_name]
        if extents[k] is None:
            continue
        rows, cols = extents[k]
        r0, r1 = max(rows.start - pad, 0), min(rows.stop + pad, n)
        c0, c1 = max(cols.start - pad, 0), min(cols.stop + pad, n)
        mask = patch[r0:r1, c0:c1] == k
        grid = PatchGrid(x=x[r0:r1, c0:c1], y=y[r0:r1, c0:c1],
                         inside_m=ndimage.distance_transform_edt(mask) * resolution,
                         resolution=resolution, rng=stream(seed, "terrain", "patch", k))
        fields = area.make(grid)
        if area.natural:
            weight = ndimage.gaussian_filter(mask.astype(np.float64), BLEND_M / 2 / resolution)
            natural_weight[r0:r1, c0:c1] += weight
        else:
            weight = mask.astype(np.float64)
        weight_sum[r0:r1, c0:c1] += weight
        for name in FIELDS:
            total[name][r0:r1, c0:c1] += weight * getattr(fields, name)
    blended = {name: total[name] / weight_sum for name in FIELDS}
    undulation = UNDULATION_M * smooth_noise(stream(seed, "terrain", "undulation"), (n, n), 3.0, resolution)
    elevation = blended["height"] + natural_weight / weight_sum * undulation
    area_of_patch = np.array([ALL_AREA_NAMES.index(name) for name in patch_areas], dtype=np.int8)
    terrain_map = TerrainMap({"elevation": elevation, "a": blended["a"], "b": blended["b"]},
                             resolution=resolution, origin_x=0.0, origin_y=0.0, frame="map")
    return SimTerrain(
        map=terrain_map,
        softness=np.clip(blended["softness"], 0.0, None).astype(np.float32),
        vegetation=np.clip(blended["vegetation"], 0.0, None).astype(np.float32),
        friction=blended["friction"].astype(np.float32),
        area_id=area_of_patch[patch],
        patch=patch,
        patch_areas=patch_areas,
        seed=seed,
        areas=allowed,
        size_m=float(size_m),
    )
