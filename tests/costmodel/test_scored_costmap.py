"""`costmodel.model.costmaps.score`: the one scoring call — the grid decision, resampling, the
heading selection over named layers, resampling back — and the `ScoredCostmap` it returns."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from costmodel import ModelError, TerrainMap
from costmodel.core.resample import RESOLUTION_TOLERANCE, resample, resample_array, same_grid
from costmodel.model.artifact import make_card
from costmodel.model.cost_model import CostModel
from costmodel.model.costmaps import planning_costmap, score
from costmodel.model.features import feature_channels
from costmodel.model.geometric import GeometricModel
from costmodel.model.members import combine
from costmodel.model.network import CostNet

RESOLUTION = 0.075


def untrained(frame: str = "map", headings: int | None = None, seed: int = 0) -> CostModel:
    """An untrained elevation-only network of 8-cell windows, with a bias that makes costs vary."""
    torch.manual_seed(seed)
    network = CostNet(feature_channels(["elevation"]))
    with torch.no_grad():
        network.body.dense2.bias.fill_(0.5 + 0.1 * seed)
    card = make_card(network, name=f"n{seed}", robot="scarab2", channels=["elevation"], window=8,
                     resolution=RESOLUTION, cost_method="velocity", max_unknown_fraction=0.25, window_frame=frame,
                     window_ahead=0, headings=headings)
    return CostModel(network, card)


def ensemble(frame: str = "map", headings: int | None = None) -> CostModel:
    return combine([untrained(frame, headings, seed) for seed in range(3)], seeds=[0, 1, 2])


def terrain(shape=(30, 34), resolution: float = RESOLUTION, seed: int = 1) -> TerrainMap:
    rng = np.random.default_rng(seed)
    elevation = np.cumsum(rng.normal(0.0, 0.02, shape), axis=1).astype(np.float32)
    elevation[5:8, 9:12] = np.nan
    return TerrainMap({"elevation": elevation}, resolution, origin_x=-1.0, origin_y=2.0, frame="odom")


def test_one_tolerance_decides_the_grid():
    assert same_grid(0.075, 0.075 * (1 + 0.5 * RESOLUTION_TOLERANCE))
    assert not same_grid(0.075, 0.075 * (1 + 2 * RESOLUTION_TOLERANCE))
    near = terrain(resolution=RESOLUTION * (1 + 0.5 * RESOLUTION_TOLERANCE))
    assert resample(near, RESOLUTION).shape == near.shape           # one grid: a copy, not a new one
    model = untrained()
    scored = score(model, near)
    assert not scored.resampled and scored.on_map_grid and scored.terrain is near
    np.testing.assert_array_equal(scored.mean, model.costmap(near))


def test_every_heading_selection_of_every_layer_from_one_call():
    model = ensemble("robot", headings=4)
    ground = terrain()
    every = score(model, ground, heading="all")
    assert every.headings == 4 and set(every.layers) == {"mean", "sigma"} and every.mean.shape == (4, 30, 34)
    np.testing.assert_array_equal(every.mean, model.costmap(ground, heading="all"))
    np.testing.assert_array_equal(every.sigma, model.costmap(ground, heading="all", layer="sigma"))
    least = score(model, ground)                                      # heading="min"
    assert least.least is least.layers
    for name in ("mean", "sigma"):
        np.testing.assert_array_equal(every.least[name], least.layers[name])
    one = score(model, ground, heading=2, layers=("sigma",))
    assert list(one.layers) == ["sigma"] and one.least is None
    np.testing.assert_array_equal(one.layers["sigma"], every.sigma[2])
    assert (every.grid.resolution, every.grid.origin_x, every.grid.origin_y, every.grid.frame) == (
        RESOLUTION, -1.0, 2.0, "odom") and every.shape == (30, 34)


def test_a_map_at_another_resolution_is_scored_on_the_models_grid_and_moved_back():
    model = ensemble()
    coarse = terrain()
    fine = resample(coarse, RESOLUTION / 2)
    on_model = score(model, fine)
    assert on_model.resampled_from == RESOLUTION / 2 and not on_model.on_map_grid
    assert on_model.grid.resolution == RESOLUTION and on_model.terrain.resolution == RESOLUTION
    np.testing.assert_array_equal(on_model.mean, model.costmap(resample(fine, RESOLUTION)))
    back = score(model, fine, resample_back=True)
    assert back.on_map_grid and back.resampled_from == RESOLUTION / 2 and back.shape == fine.shape
    assert back.terrain is fine and back.grid == fine.geometry
    for name in ("mean", "sigma"):
        np.testing.assert_array_equal(back.layers[name], resample_array(on_model.layers[name], RESOLUTION,
                                                                        RESOLUTION / 2, fine.shape, how="mean"))


def test_the_least_cost_bins_are_chosen_before_moving_back():
    model = GeometricModel("spot")
    ground = TerrainMap({"elevation": np.random.default_rng(3).normal(0, 0.05, (40, 44)).astype(np.float32)},
                        model.resolution / 2)
    every = score(model, ground, heading="all", resample_back=True)
    least = score(model, ground, resample_back=True)
    assert every.mean.shape == (16, 40, 44)
    np.testing.assert_allclose(every.least["mean"], least.mean, rtol=1e-6, equal_nan=True)


def test_layers_and_headings_a_model_lacks_are_its_own_errors():
    single = untrained()
    with pytest.raises(ModelError, match="single network and has no sigma"):
        score(single, terrain(), layers=("sigma",))
    with pytest.raises(ModelError, match="no 'sigma' layer"):
        score(GeometricModel("scarab2"), terrain(), layers=("mean", "sigma"))
    with pytest.raises(ModelError, match="heading bin 3 out of range"):
        score(single, terrain(), heading=3)
    assert list(score(single, terrain()).layers) == ["mean"] and score(single, terrain()).sigma is None


def test_planning_takes_every_bin_and_a_heading_free_model_the_least_cost():
    oriented = planning_costmap(untrained("robot", headings=4), terrain())
    assert oriented.heading == "all" and oriented.mean.shape == (4, 30, 34)
    flat = planning_costmap(GeometricModel("scarab2"), terrain())
    assert flat.heading == "min" and flat.mean.shape == (30, 34) and flat.sigma is None
