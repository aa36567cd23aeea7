"""The residual model terrex-residual-v1: every heading bin of its costmap equals the model at that
yaw on that cell alone (unknown cells, borders, tile seams, K = 1, 5, 16, 64), the selections, an
ensemble's σ, its card (the linear part as bounded data) and artifact."""

from __future__ import annotations

import json
import math

import numpy as np
import pytest
from tests.testkit.heading import random_map
from tests.testkit.residual import random_head, random_residual_model

from costmodel.core.errors import ModelError
from costmodel.model.cost_model import CostModel, load_cost_model
from costmodel.model.loading import load_model
from costmodel.model.costmaps import planning_costmap, score
from costmodel.model.members import combine, member_models
from costmodel.model.oriented import bin_heading
from costmodel.model.residual import ResidualModel, load_residual_model

CHANNELS = ["elevation"]


def relative_error(dense: np.ndarray, reference: np.ndarray) -> float:
    assert np.array_equal(np.isnan(dense), np.isnan(reference)), "scored cells differ"
    scored = np.isfinite(reference)
    return float(np.max(np.abs(dense[scored] - reference[scored]) / np.abs(reference[scored])))


@pytest.fixture(autouse=True)
def tiles_of_128(monkeypatch):
    """Tiles of 128 outputs a side, so that the 142-row maps below hold a seam of two."""
    import costmodel.model.dense

    monkeypatch.setattr(costmodel.model.dense, "DEFAULT_TILE", 128)


@pytest.mark.parametrize("count", [1, 5, pytest.param(16, marks=pytest.mark.slow)])  # 16: the slow tier (~2 s)
def test_every_bin_equals_the_model_at_its_heading_on_the_cell_alone(count):
    """Every cell (borders, unknown cells, the seam of two 128-output tiles: 142 rows) at one of
    the bins, every bin used: the network part is the heading's, one window pass for all."""
    model = random_residual_model()
    terrain = random_map((142, 40), CHANNELS)
    stack = model.costmap(terrain, heading="all", headings=count)
    assert stack.shape == (count, 142, 40) and stack.dtype == np.float32
    rows, cols = (grid.ravel() for grid in np.indices(terrain.shape))
    k = (rows * 7 + cols * 3) % count
    reference = model.score_cells(terrain, rows, cols, 2 * math.pi * k / count)
    assert relative_error(stack[k, rows, cols], reference) <= 1e-4
    scored = np.isfinite(stack[0])
    assert scored.sum() > 0.4 * scored.size and not scored[23:25, 33:35].any()
    assert not scored[:8].any() and not scored[-7:].any() and not scored[:, :8].any()   # the window's border
    if count > 1:     # the heading matters
        spread = stack[:, scored].max(axis=0) - stack[:, scored].min(axis=0)
        assert np.median(spread) > 0.05


@pytest.mark.slow  # a 142-row map scored at 64 bins and per cell (~2 s)
def test_sixty_four_bins_and_the_selections():
    """K = 64, each cell at one of the bins; "min" is the least of "all", a bin that bin, and a
    cell is scored in every bin or in none."""
    model = random_residual_model(seed=2)
    terrain = random_map((142, 40), CHANNELS, seed=3)
    stack = model.costmap(terrain, heading="all", headings=64)
    rows, cols = (grid.ravel() for grid in np.indices(terrain.shape))
    k = (rows * 7 + cols * 3) % 64
    reference = model.score_cells(terrain, rows, cols, 2 * math.pi * k / 64)
    assert relative_error(stack[k, rows, cols], reference) <= 1e-4
    assert (np.isnan(stack).all(axis=0) | np.isfinite(stack).all(axis=0)).all()
    least = model.costmap(terrain, headings=64)
    np.testing.assert_array_equal(least, np.where(np.isfinite(stack[0]), np.nanmin(
        np.where(np.isfinite(stack), stack, np.inf), axis=0), np.nan))
    np.testing.assert_array_equal(model.costmap(terrain, heading=9, headings=64), stack[9])
    with pytest.raises(ModelError, match="heading bin 16 out of range"):
        model.costmap(terrain, heading=16)


def test_a_continuous_yaw_and_bad_input():
    model = random_residual_model()
    terrain = random_map((60, 50), CHANNELS)
    rows, cols = np.array([30, 31, 40]), np.array([20, 25, 30])
    yaw = np.array([0.1, 2.0, -1.3])
    one = np.array([model.score_cells(terrain, rows[i:i + 1], cols[i:i + 1], yaw[i])[0] for i in range(3)])
    np.testing.assert_array_equal(model.score_cells(terrain, rows, cols, yaw), one)
    with pytest.raises(ModelError, match="needs the yaw"):
        model.score_cells(terrain, rows, cols)
    with pytest.raises(ModelError, match="finite radians"):
        model.score_cells(terrain, rows, cols, np.array([0.0, np.nan, 1.0]))
    with pytest.raises(ModelError, match="one per cell"):
        model.score_cells(terrain, rows, cols, np.zeros(2))


def test_an_ensemble_shares_the_linear_part_and_its_sigma_is_the_networks():
    head = random_head(5)
    members = [random_residual_model(seed=s, head=head) for s in (0, 1, 2)]
    ensemble = combine(members, seeds=[0, 1, 2])
    assert isinstance(ensemble, ResidualModel) and ensemble.layer_names == ("mean", "sigma")
    terrain = random_map((60, 40), CHANNELS, seed=4)
    layers = ensemble.costmap_layers(terrain, heading="all", headings=5)
    singles = np.stack([m.costmap(terrain, heading="all", headings=5) for m in members])
    np.testing.assert_allclose(layers["mean"], singles.mean(axis=0), rtol=1e-5, atol=1e-6)
    net_sigma = ensemble.net_model.costmap(terrain, layer="sigma")
    for k in range(5):
        np.testing.assert_array_equal(layers["sigma"][k], net_sigma)
    least = ensemble.costmap_layers(terrain, headings=5)
    np.testing.assert_array_equal(least["sigma"], net_sigma)
    rows, cols = (index[::7] for index in np.nonzero(np.isfinite(layers["mean"][0])))
    np.testing.assert_allclose(ensemble.score_cells(terrain, rows, cols, bin_heading(3, 5)), layers["mean"][3][rows, cols],
                               rtol=1e-4)
    assert [type(m) for m in member_models(ensemble)] == [ResidualModel] * 3
    with pytest.raises(Exception, match="differ in architecture"):
        combine([members[0], random_residual_model(seed=1, head=random_head(6))], seeds=[0, 1])


def test_score_and_planning_take_it_as_any_model():
    model = random_residual_model(headings=8)
    terrain = random_map((60, 50), CHANNELS)
    scored = score(model, terrain, heading="all")
    assert scored.headings == 8 and scored.mean.shape == (8, 60, 50)
    planned = planning_costmap(model, terrain)
    np.testing.assert_array_equal(planned.mean, scored.mean)
    np.testing.assert_array_equal(score(model, terrain).mean, model.costmap(terrain))


def test_the_artifact_round_trips_and_its_linear_part_is_checked(tmp_path):
    model = random_residual_model()
    terrain = random_map((60, 50), CHANNELS)
    model.save(tmp_path / "m")
    loaded = load_model(tmp_path / "m")
    assert isinstance(loaded, ResidualModel) and loaded.head == model.head
    np.testing.assert_array_equal(loaded.costmap(terrain), model.costmap(terrain))
    assert isinstance(load_residual_model(tmp_path / "m"), ResidualModel)
    with pytest.raises(ModelError, match="is not 'terrex-cnn-v1'.*load_model"):
        load_cost_model(tmp_path / "m")
    with pytest.raises(ModelError, match="a CostModel holds a terrex-cnn-v1 card"):
        CostModel(model.network, model.card)
    weights = (tmp_path / "m" / "model.safetensors").read_bytes()
    card = json.loads((tmp_path / "m" / "card.json").read_text())
    for change, message in [
            ({"weights": [1.0] * 3}, "weights must be 9 finite numbers"),
            ({"weights": [float("nan")] * 9}, "weights must be 9 finite numbers"),
            ({"weights": ["1"] * 9}, "weights must be 9 finite numbers"),
            ({"intercept": 1e9}, "intercept must be a finite number"),
            ({"level": None}, "level must be a finite number"),
            ({"footprint": [1.1, -0.5]}, "footprint must be"),
            ({"features": "other"}, "must use the features"),
            ({"names": ["pitch_slope"]}, "must use the features")]:
        bad = json.loads(json.dumps(card))
        bad["architecture"]["linear"].update(change)
        with pytest.raises(ModelError, match=message):
            ResidualModel.from_bytes(weights, bad)
    bad = json.loads(json.dumps(card))
    del bad["architecture"]["linear"]
    with pytest.raises(ModelError, match="needs a linear block"):
        ResidualModel.from_bytes(weights, bad)
    bad = json.loads(json.dumps(card))
    bad["window_frame"] = "robot"
    with pytest.raises(ModelError, match="window_frame must be 'map'"):
        ResidualModel.from_bytes(weights, bad)
