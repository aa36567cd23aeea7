"""The relief readout of ``terrex-fourier-v1`` (``FourierArchitecture.relief_readout``,
``costmodel.model.fourier.relief_terms``): it reads the relief layer at the footprint windows'
centres around the cell into z(θ) through dense2, its card field is absent when off (older cards
load as before) and bounded when on. Its costmaps' exactness is tested with the others in
test_heading_model.py, its crops in test_heading_crops.py, the fall-back in test_heading_training.py."""

from __future__ import annotations

import json

import numpy as np
import pytest
import torch
from tests.testkit.heading import CHANNELS, random_heading_model, random_map

from costmodel.core.errors import ModelError
from costmodel.core.terrain_map import TerrainMap
from costmodel.model.card_checks import validate_card
from costmodel.model.derived import RELIEF, relief_layer
from costmodel.model.features import feature_channels
from costmodel.model.fourier import FourierArchitecture, FourierNet, heading_basis, readout_kernels
from costmodel.model.heading_model import load_heading_model

READOUT = (0.025, 0.05, 0.1)
RELIEF_CHANNELS = [*CHANNELS, RELIEF]


def corner_relief(terrain) -> np.ndarray:
    """The relief (metres) at every corner: the mean of its four cells' relief, 0 where one is unknown."""
    relief = relief_layer(terrain.layer("elevation"), terrain.resolution).astype(np.float64)
    corners = (relief[:-1, :-1] + relief[:-1, 1:] + relief[1:, :-1] + relief[1:, 1:]) / 4
    return np.where(np.isfinite(corners), corners, 0.0)


def test_the_readout_reads_the_relief_at_the_footprint_centres_around_the_cell():
    """With the trunk's part of dense2 zero, a cell's coefficients are the relief readout alone:
    the transforms 1/(1 + (R/r)²) of the relief at the centre of each footprint window within the
    reach (the window of cell p, 8 cells, is centred on the corner below and left of p), the
    centre's into its own coefficients and the others through the readout circles' stencil."""
    model = random_heading_model(window=14, harmonics=4, reach=3, channels=RELIEF_CHANNELS, relief_readout=READOUT)
    network = model.network
    dense = network.architecture.dense
    with torch.no_grad():
        network.body.dense2.weight[:, :dense] = 0.0
        network.body.dense2.bias.zero_()
        mix = network.body.dense2.weight[:, dense:].double().numpy()      # [J + G, 3]
    terrain = random_map((60, 50), seed=4)
    coefficients = model.coefficient_map(terrain)
    relief = corner_relief(terrain)
    terms = 1.0 / (1.0 + (relief[None] / np.array(READOUT)[:, None, None]) ** 2)      # [3, H-1, W-1]
    readout = np.einsum("ls,shw->lhw", mix, terms)                                   # dense2 at every corner
    count, reach = 9, 3
    kernels = readout_kernels(reach, 4)
    rows, cols = np.nonzero(np.isfinite(coefficients[0]))
    assert rows.size > 1000
    checked = 0
    for r, c in zip(rows[::7], cols[::7]):
        centre = (r - 1, c - 1)
        expected = readout[:count, centre[0], centre[1]].copy()
        for g in range(1, reach + 1):
            patch = readout[count + g - 1, centre[0] - reach:centre[0] + reach + 1, centre[1] - reach:centre[1] + reach + 1]
            expected += np.einsum("jab,ab->j", kernels[:, g - 1], patch)
        np.testing.assert_allclose(coefficients[:, r, c], expected, rtol=1e-4, atol=1e-5)
        checked += 1
    assert checked > 150


def test_a_riser_ahead_raises_the_cost_along_the_heading_that_faces_it():
    """A single step across the map: with the readout's one weight saying "relief two cells ahead
    is dear" (h_2 = −2 · 1/(1 + (R / 0.05 m)²)), the cell whose footprint centre lies two corners
    before the riser costs more facing it than facing away, and a cell far from it has no heading."""
    model = random_heading_model(window=14, harmonics=4, reach=3, channels=RELIEF_CHANNELS, relief_readout=READOUT)
    network = model.network
    dense, count = network.architecture.dense, 9
    with torch.no_grad():
        network.body.dense2.weight.zero_()
        network.body.dense2.bias.zero_()
        network.body.dense2.weight[count + 1, dense + 1] = -2.0
    elevation = np.zeros((40, 60), dtype=np.float32)
    elevation[:, 41:] = 0.15                           # a riser between columns 40 and 41 (x grows east)
    flat = np.zeros_like(elevation)
    terrain = TerrainMap({"elevation": elevation, "a": flat, "b": flat}, 0.075)
    coefficients = model.coefficient_map(terrain).astype(np.float64)
    east, west = heading_basis(np.array([0.0, np.pi]), 4)
    facing = coefficients[:, 20, 39]                   # its footprint centre: corner column 38, the riser's 40
    assert east @ facing > west @ facing + 0.5
    far = coefficients[:, 20, 9]                       # 30 cells from the riser
    assert abs(east @ far - west @ far) < 1e-4


def test_a_card_without_the_readout_is_as_before_and_one_with_it_round_trips(tmp_path):
    plain = random_heading_model()
    layers = plain.card["architecture"]["layers"]
    assert "relief_readout" not in layers
    assert FourierArchitecture.from_dict(layers) == plain.network.architecture
    assert FourierArchitecture.from_dict(layers).to_dict() == layers
    model = random_heading_model(channels=RELIEF_CHANNELS, relief_readout=READOUT)
    folder = model.save(tmp_path / "readout")
    card = json.loads((folder / "card.json").read_text())
    assert card["architecture"]["layers"]["relief_readout"] == list(READOUT)
    assert card["architecture"]["layers"]["relief_into"] == "dense2"
    assert card["architecture"]["layers"]["relief_trunk"] is True
    assert card["normalisation"]["derived"] == {RELIEF: "terrex-relief-v1"}
    assert model.network.body.dense2.in_features == model.network.architecture.dense + 3
    assert "relief_scales" not in model.network.state_dict()       # fixed, not a weight
    terrain = random_map((50, 40))
    np.testing.assert_array_equal(load_heading_model(folder).costmap(terrain, heading="all"),
                                  model.costmap(terrain, heading="all"))


@pytest.mark.parametrize("field,value", [*(("relief_readout", value) for value in (
    [0.0], [-0.05], [1.5], [float("nan")], "0.05", [True], [0.05] * 9, 0.05)), ("relief_into", "dense3"),
    ("relief_into", None), ("relief_trunk", "no"), ("relief_trunk", 0)])
def test_readout_fields_that_do_not_fit_are_refused(field, value):
    card = random_heading_model(channels=RELIEF_CHANNELS, relief_readout=READOUT).card
    card["architecture"]["layers"][field] = value
    with pytest.raises(ModelError, match=field):
        validate_card(card)


def test_without_relief_trunk_only_the_readout_reads_the_relief():
    """relief_trunk=False: the trunk's outputs do not move with the relief feature (conv1 sees it
    as 0); the readout's terms do."""
    model = random_heading_model(channels=RELIEF_CHANNELS, relief_readout=READOUT, relief_into="dense1",
                                 relief_trunk=False)
    network = model.network
    x = torch.randn(4, len(network.features), 13, 13)
    moved = x.clone()
    moved[:, network.features.index(RELIEF)] += 3.0
    trunk = network.body[:9]
    with torch.inference_mode():
        np.testing.assert_array_equal(trunk(network.trunk_input(moved)).numpy(), trunk(network.trunk_input(x)).numpy())
        assert not torch.allclose(network.outputs(moved), network.outputs(x))
    with pytest.raises(ModelError, match="relief_trunk"):
        FourierArchitecture(relief_trunk=False)              # only with a readout


def test_a_readout_needs_the_relief_layer():
    card = random_heading_model(channels=RELIEF_CHANNELS, relief_readout=READOUT).card
    card["channels"] = CHANNELS
    with pytest.raises(ModelError, match="relief_readout reads the layer elevation.relief"):
        validate_card(card)
    with pytest.raises(ModelError, match="elevation.relief"):
        FourierNet(feature_channels(CHANNELS), FourierArchitecture(harmonics=2, reach=3, relief_readout=READOUT))
