"""The heading-aware geometric features (costmodel.model.heading_features): every cell of a dense
``[K, H, W]`` equals the single pose at yaw 2πk/K, on borders and with unknown cells; planes give
the slopes they should; unknown cells take their nearest known neighbour's elevation."""

import math

import numpy as np
import pytest
from scipy import ndimage

from costmodel.core.terrain_map import TerrainMap
from costmodel.model import heading_features as hf

FOOTPRINT = (1.1, 0.5)   # spot's, metres
RESOLUTION = 0.075


def rough_map(rows: int = 41, cols: int = 53, holes: bool = True) -> TerrainMap:
    rng = np.random.default_rng(3)
    elevation = np.cumsum(rng.normal(0.0, 0.02, (rows, cols)), axis=1) + np.cumsum(rng.normal(0.0, 0.02, (rows, cols)),
                                                                                    axis=0)
    if holes:
        elevation[10:16, 20:27] = np.nan
        elevation[rng.integers(0, rows, 25), rng.integers(0, cols, 25)] = np.nan
    return TerrainMap({"elevation": elevation.astype(np.float32)}, RESOLUTION)


def scipy_fields(terrain: TerrainMap, n_f: int, n_w: int) -> np.ndarray:
    """The fields by scipy's box filters (``mode="nearest"``): g_x, g_y, roughness, level, strip."""
    z = hf.filled_elevation(terrain)
    z = z - z.mean()
    offsets = (np.arange(n_f) - n_f // 2) * terrain.resolution
    norm = float(np.sum(offsets ** 2))
    mean = ndimage.uniform_filter(z, n_f, mode="nearest")
    gx = ndimage.correlate1d(ndimage.uniform_filter1d(z, n_f, axis=0, mode="nearest"), offsets, axis=1,
                             mode="nearest") / norm
    gy = ndimage.correlate1d(ndimage.uniform_filter1d(z, n_f, axis=1, mode="nearest"), offsets, axis=0,
                             mode="nearest") / norm
    variance = ndimage.uniform_filter(z * z, n_f, mode="nearest") - mean ** 2 - (gx ** 2 + gy ** 2) * norm / n_f
    return np.stack([gx, gy, np.sqrt(np.maximum(variance, 0.0)), mean,
                     ndimage.uniform_filter(z, n_w, mode="nearest")])


@pytest.mark.parametrize(("footprint", "boxes"), [(FOOTPRINT, (11, 7)), ((0.3, 0.9), (9, 13)), ((0.05, 0.05), (3, 1))])
def test_the_fields_are_the_box_filters_of_the_elevation(footprint, boxes):
    """The one-pass fields equal scipy's filters, edge-padded (a robot wider than long: the strip's
    box larger than the footprint's; a tiny one: the footprint's box 3 cells at least)."""
    terrain = rough_map(23, 31)
    fields = hf.feature_fields(terrain, footprint)
    reference = np.pad(scipy_fields(terrain, *boxes), ((0, 0), (fields.margin,) * 2, (fields.margin,) * 2), mode="edge")
    assert fields.padded.dtype == np.float32
    np.testing.assert_allclose(fields.padded, reference, rtol=1e-5, atol=1e-6)
    banded = hf.feature_fields(terrain, footprint, map_bands=lambda band, firsts: [band(f) for f in firsts[::-1]],
                               bands=4)
    np.testing.assert_array_equal(banded.padded, fields.padded)


@pytest.mark.parametrize("count", [1, 5, 16, 64])
def test_dense_bins_equal_single_poses_everywhere(count):
    terrain = rough_map()
    fields = hf.feature_fields(terrain, FOOTPRINT)
    weights = np.random.default_rng(count).normal(0.0, 1.0, len(hf.FEATURES))
    headings = 2 * np.pi * np.arange(count) / count
    dense = hf.dense_linear(fields, headings, weights, 0.3)
    assert dense.shape == (count, *terrain.shape) and dense.dtype == np.float32
    rows, cols = (grid.ravel() for grid in np.indices(terrain.shape))   # every cell: borders and holes too
    for k in range(count):
        single = hf.linear_value(hf.pose_features(fields, rows, cols, 2 * math.pi * k / count), weights, 0.3)
        assert np.isfinite(single).all()
        np.testing.assert_allclose(dense[k].ravel(), single, rtol=1e-6, atol=1e-6 * np.abs(single).max())


def test_a_plane_has_its_slopes_and_no_roughness_or_twist():
    rows, cols = np.indices((60, 70))
    gx, gy = 0.2, -0.1                                       # rise per metre along +x (cols) and +y (rows)
    terrain = TerrainMap({"elevation": (gx * cols + gy * rows) * RESOLUTION}, RESOLUTION)
    fields = hf.feature_fields(terrain, FOOTPRINT)
    yaw = np.linspace(0, 2 * np.pi, 9)[:-1]
    centre = np.full(yaw.size, 30), np.full(yaw.size, 35)
    features = dict(zip(hf.FEATURES, hf.pose_features(fields, *centre, yaw).T))
    u = np.stack([np.cos(yaw), np.sin(yaw)], axis=1)
    v = np.stack([-np.sin(yaw), np.cos(yaw)], axis=1)
    np.testing.assert_allclose(features["pitch_slope"], np.abs(u @ [gx, gy]), atol=1e-5)
    np.testing.assert_allclose(features["roll_slope"], np.abs(v @ [gx, gy]), atol=1e-5)
    np.testing.assert_allclose(features["slope_ahead"], np.abs(u @ [gx, gy]), atol=1e-5)
    np.testing.assert_allclose(features["roughness"], 0.0, atol=1e-3)
    np.testing.assert_allclose(features["twist"], 0.0, atol=1e-5)
    # FL − RR = g · (length u + width v): the larger diagonal rise over the diagonal
    length, width = FOOTPRINT
    rise = np.maximum(np.abs(length * (u @ [gx, gy]) + width * (v @ [gx, gy])),
                      np.abs(length * (u @ [gx, gy]) - width * (v @ [gx, gy]))) / math.hypot(length, width)
    np.testing.assert_allclose(features["diagonal_rise"], rise, atol=1e-5)
    # the strip's points rise by d (g · u), d from length / 2 to AHEAD_M
    near, far = length / 2 * (u @ [gx, gy]), hf.AHEAD_M * (u @ [gx, gy])
    np.testing.assert_allclose(features["step_up"], np.maximum(near, far), atol=1e-5)
    np.testing.assert_allclose(features["step_down"], -np.minimum(near, far), atol=1e-5)


def test_a_step_ahead_is_seen_in_its_heading_only():
    elevation = np.zeros((60, 60), dtype=np.float32)
    elevation[:, 40:] = 0.2                                  # a 20 cm step 10 cells (0.75 m) east of column 30
    fields = hf.feature_fields(TerrainMap({"elevation": elevation}, RESOLUTION), FOOTPRINT)
    east, west = hf.pose_features(fields, np.array([30, 30]), np.array([30, 30]), np.array([0.0, np.pi]))
    step_up = hf.FEATURES.index("step_up")
    assert east[step_up] > 0.15 and abs(west[step_up]) < 1e-6


def test_unknown_cells_take_the_nearest_known_elevation():
    elevation = rough_map(holes=False).layer("elevation").copy()
    value = elevation[20, 30]
    for r, c in ((19, 30), (21, 30), (20, 29), (20, 31)):     # the hole's nearest known cells, all one value
        elevation[r, c] = value
    holed = elevation.copy()
    holed[20, 30] = np.nan
    filled = hf.feature_fields(TerrainMap({"elevation": holed}, RESOLUTION), FOOTPRINT)
    known = hf.feature_fields(TerrainMap({"elevation": elevation}, RESOLUTION), FOOTPRINT)
    np.testing.assert_array_equal(filled.padded, known.padded)
    nothing = TerrainMap({"elevation": np.full((20, 20), np.nan, dtype=np.float32)}, RESOLUTION)
    features = hf.pose_features(hf.feature_fields(nothing, FOOTPRINT), np.array([0, 19]), np.array([0, 10]), 1.0)
    np.testing.assert_array_equal(features, 0.0)


def test_off_the_map_reads_are_the_edge():
    """A cell on the east border facing east reads the border beyond it: on a map flat along x the
    features equal those of the same cell facing into the map across."""
    rows = np.indices((40, 40))[0]
    terrain = TerrainMap({"elevation": (0.05 * rows * RESOLUTION).astype(np.float32)}, RESOLUTION)
    fields = hf.feature_fields(terrain, FOOTPRINT)
    out, inward = hf.pose_features(fields, np.array([20, 20]), np.array([39, 39]), np.array([0.0, np.pi]))
    np.testing.assert_allclose(out, inward, atol=1e-6)
