"""The derived relief layer (``costmodel.model.derived``, ``elevation.relief``): the simulator's own
relief on a map of the true ground, free of the datum, turned with the map, unknown where the
elevation is; its card field; the training's windows cut from the whole map's layer."""

from __future__ import annotations

import json

import numpy as np
import pytest
from tests.testkit.heading import CHANNELS, RESOLUTION, random_heading_model, random_map
from tests.testkit.synthetic import synthetic_run

from costmodel.core.errors import ModelError
from costmodel.core.terrain_map import TerrainMap
from costmodel.learn.training import train
from costmodel.model.card_checks import validate_card
from costmodel.model.derived import RELIEF, RELIEF_ID, relief_layer
from costmodel.model.features import compute_features, normalisation
from costmodel.model.fourier import FOURIER_ID
from costmodel.model.heading_model import HeadingModel, load_heading_model
from costmodel.model.samples import corner_windows, extract_samples
from costmodel.sim import generate_terrain
from costmodel.sim.physics import relief_m

RELIEF_CHANNELS = [*CHANNELS, RELIEF]


@pytest.fixture(scope="module")
def steps():
    return generate_terrain(3, areas=["steps", "grass"], size_m=6.0)


def test_on_the_true_ground_it_is_the_relief_the_simulators_legs_meet(steps):
    # scarab2 meets relief within its leg's reach of 0.15 m, the layer's radius
    expected = relief_m(steps.ground, steps.map.resolution, 0.15)
    got = relief_layer(steps.ground, steps.map.resolution)
    assert got.dtype == np.float32 and got.shape == steps.ground.shape
    np.testing.assert_allclose(got, expected, atol=1e-6)
    assert expected.max() > 0.1                          # the steps' risers are in it


def test_it_is_free_of_the_datum_and_turns_with_the_map(steps):
    z = steps.ground.astype(np.float32)
    relief = relief_layer(z, RESOLUTION)
    np.testing.assert_allclose(relief_layer(z + np.float32(3.0), RESOLUTION), relief, atol=1e-5)
    # every element of D4 (the training's augmentation) maps the layer as it maps the map
    for turn in (lambda a: a.T, lambda a: a[:, ::-1], lambda a: a[::-1], lambda a: a[::-1].T):
        np.testing.assert_allclose(relief_layer(np.ascontiguousarray(turn(z)), RESOLUTION), turn(relief), atol=1e-6)
    # a plane has none away from the borders (the detrend's smooth replicates the edge)
    rows, cols = np.mgrid[0:80, 0:80]
    plane = relief_layer(0.02 * cols - 0.01 * rows, RESOLUTION)
    assert np.abs(plane[20:-20, 20:-20]).max() < 1e-9


def test_unknown_elevations_are_unknown_in_the_layer_and_nowhere_else():
    terrain = random_map((60, 50))
    elevation = terrain.layer("elevation")
    relief = relief_layer(elevation, RESOLUTION)
    np.testing.assert_array_equal(np.isnan(relief), ~np.isfinite(elevation))
    assert np.isnan(relief_layer(np.full((9, 9), np.nan), RESOLUTION)).all()


def test_the_card_records_the_layer_and_older_cards_stay_as_they_were():
    assert "derived" not in normalisation(CHANNELS)            # a card without it: as before
    card = random_heading_model(window=8, harmonics=2, reach=0, channels=RELIEF_CHANNELS).card
    assert card["normalisation"]["derived"] == {RELIEF: RELIEF_ID}
    assert card["normalisation"]["feature_channels"][-1] == RELIEF
    for derived in ({RELIEF: "terrex-relief-v9"}, {"a": RELIEF_ID}, [RELIEF]):
        changed = json.loads(json.dumps(card))
        changed["normalisation"]["derived"] = derived
        with pytest.raises(ModelError, match="normalisation.derived"):
            validate_card(changed)


def test_the_model_computes_its_own_layer_from_the_maps_elevation(tmp_path):
    model = random_heading_model(window=10, harmonics=2, reach=1, channels=RELIEF_CHANNELS)
    terrain = random_map((50, 40))
    costs = model.costmap(terrain, heading="all", headings=4)
    assert np.isfinite(costs).mean() > 0.4
    # a layer of that name on the map is not read, and the saved model scores the same
    carrying = TerrainMap({**terrain.layers, RELIEF: np.zeros(terrain.shape, np.float32)}, RESOLUTION,
                          origin_x=terrain.origin_x, origin_y=terrain.origin_y)
    np.testing.assert_array_equal(model.costmap(carrying, heading="all", headings=4), costs)
    loaded = load_heading_model(model.save(tmp_path / "relief"))
    np.testing.assert_array_equal(loaded.costmap(terrain, heading="all", headings=4), costs)
    # the relief reaches the costs: the same map with its risers smoothed away costs otherwise
    smooth = TerrainMap({**terrain.layers, "elevation": np.full(terrain.shape, 3.0, np.float32)}, RESOLUTION)
    assert not np.allclose(model.costmap(smooth), model.costmap(terrain), equal_nan=True)
    # a map without an elevation cannot give the layer: a clear error naming it
    with pytest.raises(ModelError, match=RELIEF):
        model.costmap(TerrainMap({name: terrain.layer(name) for name in ("a", "b")}, RESOLUTION))


def test_training_windows_are_cut_from_the_whole_maps_layer():
    run = synthetic_run(0, size=48, poses=200)
    samples = extract_samples([run], channels=RELIEF_CHANNELS, window=8, cost="velocity")
    assert samples.channels[-1] == RELIEF and len(samples) > 20
    layer = relief_layer(run.map.layer("elevation"), run.map.resolution)
    cells = np.stack([*run.map.stack(CHANNELS), layer])
    whole = compute_features(cells, RELIEF_CHANNELS, run.map.resolution)
    rows, cols = samples.cells[:, 0] + 8 // 2, samples.cells[:, 1] + 8 // 2
    np.testing.assert_array_equal(samples.features, corner_windows(whole, rows, cols, 8))


def test_a_training_with_the_layer_builds_a_model_that_reads_it():
    runs = [synthetic_run(seed, size=48, poses=300) for seed in range(3)]
    model = train(runs, robot="scarab2", cost="velocity", epochs=1, architecture_id=FOURIER_ID, seed=4,
                  channels=RELIEF_CHANNELS)
    assert isinstance(model, HeadingModel) and model.card["normalisation"]["derived"] == {RELIEF: RELIEF_ID}
    assert model.network.input_channels[-1] == RELIEF
    terrain = runs[0].map
    rows, cols = (grid.ravel() for grid in np.indices(terrain.shape))
    dense = model.costmap(terrain, heading=3, headings=8)
    alone = model.score_cells(terrain, rows, cols, 2 * np.pi * 3 / 8).reshape(terrain.shape)
    assert np.array_equal(np.isnan(dense), np.isnan(alone)) and np.isfinite(dense).any()
    np.testing.assert_allclose(dense, alone, rtol=1e-4)
