"""The costmap kernels (dense, heading features, oriented resampling, stacked logits) at their
edges: 1-cell, 1-row and 1-column maps, maps the size of the window and one cell larger, tiles and
bands of a few positions (seams everywhere), footprints from a few centimetres to larger than the
map, K = 1, 5, 16 and 64 — every cell against the one-window or one-pose answer. Seeded; with
``NUMBA_BOUNDSCHECK=1`` (and a separate ``NUMBA_CACHE_DIR``) an out-of-bounds read is an IndexError."""

from __future__ import annotations

import numpy as np
import pytest
from tests.testkit.dense import every_cell, random_map, random_model
from tests.testkit.heading import random_map as rough_map
from tests.testkit.oriented import oriented_model
from tests.testkit.stacked import random_classifier, stack_head

import costmodel.model.dense
from costmodel.core.terrain_map import TerrainMap
from costmodel.model import heading_features as hf
from costmodel.model.oriented import bin_heading
from costmodel.model.stacked import stacked

RESOLUTION = 0.075
EDGE_SHAPES = [(1, 1), (1, 9), (11, 1), (2, 2), (3, 17)]


def assert_scored_like(costmap: np.ndarray, reference: np.ndarray, rtol: float) -> None:
    """The same cells scored (NaN elsewhere) and, where scored, the same costs within ``rtol``."""
    np.testing.assert_array_equal(np.isnan(costmap), np.isnan(reference))
    scored = ~np.isnan(reference)
    np.testing.assert_allclose(costmap[scored], reference[scored], rtol=rtol, atol=1e-6)


@pytest.mark.parametrize("trial", range(6))
def test_heading_features_of_edge_maps_equal_single_poses(trial):
    rng = np.random.default_rng(100 + trial)
    shape = EDGE_SHAPES[trial % len(EDGE_SHAPES)] if trial < len(EDGE_SHAPES) else (23, 4)
    elevation = rng.normal(0.0, 0.05, shape).astype(np.float32)
    elevation[rng.random(shape) < 0.2] = np.nan
    terrain = TerrainMap({"elevation": elevation}, RESOLUTION)
    footprint = (float(rng.uniform(0.02, 3.0)), float(rng.uniform(0.02, 3.0)))   # tiny to beyond the map
    bands = int(rng.integers(1, 5))
    fields = hf.feature_fields(terrain, footprint, map_bands=lambda band, firsts: [band(f) for f in firsts[::-1]],
                               bands=bands)
    count = (1, 5, 16, 64)[trial % 4]
    headings = 2 * np.pi * np.arange(count) / count
    weights = rng.normal(0.0, 1.0, len(hf.FEATURES))
    dense = hf.dense_linear(fields, headings, weights, 0.3)
    rows, cols = every_cell(terrain)
    for k in range(count):
        single = hf.linear_value(hf.pose_features(fields, rows, cols, headings[k]), weights, 0.3)
        np.testing.assert_allclose(dense[k].ravel(), single, rtol=1e-6, atol=1e-6 * max(1.0, np.abs(single).max()))
    least = hf.dense_linear(fields, headings, weights, 0.3, least=True)
    np.testing.assert_array_equal(least[0], dense.min(axis=0))
    first = int(rng.integers(0, shape[0]))
    part = hf.dense_linear(fields, headings, weights, 0.3, rows=(first, shape[0]))
    np.testing.assert_array_equal(part, dense[:, first:])


@pytest.mark.parametrize("window, tile", [(6, 1), (7, 2), (6, 3)])
def test_dense_costmaps_of_maps_near_the_window_size_in_tiny_tiles(monkeypatch, window, tile):
    monkeypatch.setattr(costmodel.model.dense, "DEFAULT_TILE", tile)
    model = random_model(["elevation", "a"], window, seed=window)
    for shape in [(1, 1), (1, 3 * window), (window - 1, window + 4), (window, window), (window + 1, window),
                  (window + 2, 2 * window + 1)]:
        terrain = random_map(shape, ["elevation", "a"], seed=shape[0], holes=False)
        costmap = model.costmap(terrain)
        assert costmap.shape == shape
        reference = model.score_cells(terrain, *every_cell(terrain)).reshape(shape)
        assert_scored_like(costmap, reference, 1e-4)
        assert np.isfinite(reference).any() == (min(shape) >= window)


@pytest.mark.parametrize("headings, band", [(1, 1), (5, 2), (16, 3)])
def test_oriented_costmaps_of_small_maps_in_thin_bands(monkeypatch, headings, band):
    monkeypatch.setattr(costmodel.model.dense, "BAND", band)
    model = oriented_model(["elevation"], 6, ahead=headings % 3, headings=headings)
    for shape in [(1, 1), (1, 14), (6, 6), (9, 7), (13, 5)]:
        terrain = random_map(shape, ["elevation"], seed=shape[1], holes=False)
        stack = model.costmap(terrain, heading="all")
        assert stack.shape == (headings, *shape)
        rows, cols = every_cell(terrain)
        for k in range(headings):
            reference = model.score_cells(terrain, rows, cols, yaw=bin_heading(k, headings)).reshape(shape)
            assert_scored_like(stack[k], reference, 1e-4)


def test_stacked_heading_costmaps_of_edge_maps_are_the_pose_probabilities():
    weights = dict(zip(hf.FEATURES, (0.8, -0.5, 12.0, 6.0, -4.0, 1.5, 3.0, -2.5, 2.0)))
    model = stacked(random_classifier("fourier"), stack_head(weights), {})
    for shape in [(1, 1), (1, 20), (17, 1), (14, 14), (15, 16)]:
        terrain = rough_map(shape, seed=shape[0])
        every = model.costmap(terrain, heading="all")
        assert every.shape == (model.headings, *shape)
        rows, cols = every_cell(terrain)
        for k in range(model.headings):
            pose = model.score_cells(terrain, rows, cols, np.full(rows.size, bin_heading(k, model.headings)))
            assert_scored_like(every[k], pose.reshape(shape), 1e-4)
        np.testing.assert_array_equal(model.costmap(terrain), np.min(every, axis=0))
