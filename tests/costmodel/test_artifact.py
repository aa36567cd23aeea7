"""Model artifacts: round trip, and everything that is not a matching safetensors + card is refused."""

from __future__ import annotations

import json
import pickle

import numpy as np
import pytest
import torch
from safetensors.torch import save as save_safetensors
from tests.testkit.dense import random_map, random_model

import costmodel
from costmodel.model.artifact import CARD_FILE, WEIGHTS_FILE, sha256
from costmodel.core.errors import ModelError
from costmodel.model.cost_model import CostModel
from costmodel.core.terrain_map import TerrainMap

CHANNELS = ["elevation", "a", "b"]


@pytest.fixture()
def saved(tmp_path):
    model = random_model(CHANNELS, 8)
    directory = model.save(tmp_path / "model")
    return model, directory


def test_round_trip_keeps_card_and_predictions(saved):
    model, directory = saved
    loaded = costmodel.load_model(directory)
    assert loaded.card == model.card
    assert loaded.card["weights_sha256"] == sha256((directory / WEIGHTS_FILE).read_bytes())
    assert (loaded.robot, loaded.channels, loaded.window, loaded.resolution, loaded.cost_method) == (
        "scarab2", CHANNELS, 8, 0.075, "velocity")
    terrain = random_map((30, 30), CHANNELS)
    np.testing.assert_array_equal(loaded.costmap(terrain), model.costmap(terrain))


def test_from_bytes_validates_like_load(saved):
    _, directory = saved
    weights = (directory / WEIGHTS_FILE).read_bytes()
    card = json.loads((directory / CARD_FILE).read_text())
    assert CostModel.from_bytes(weights, card).card == card
    with pytest.raises(ModelError, match="weights_sha256"):
        CostModel.from_bytes(weights[:-4] + b"\0\0\0\0", card)


def test_a_pickle_is_refused_even_with_a_matching_hash(saved):
    model, directory = saved
    pickled = pickle.dumps(model.network.state_dict())
    (directory / WEIGHTS_FILE).write_bytes(pickled)
    card = json.loads((directory / CARD_FILE).read_text())
    card["weights_sha256"] = sha256(pickled)
    (directory / CARD_FILE).write_text(json.dumps(card))
    with pytest.raises(ModelError, match="not a safetensors file"):
        costmodel.load_model(directory)
    torch.save(model.network.state_dict(), directory / WEIGHTS_FILE)
    with pytest.raises(ModelError, match="not a safetensors file"):
        costmodel.load_model(directory)


def test_tampered_weights_are_refused(saved):
    _, directory = saved
    data = bytearray((directory / WEIGHTS_FILE).read_bytes())
    data[-1] ^= 0x01
    (directory / WEIGHTS_FILE).write_bytes(bytes(data))
    with pytest.raises(ModelError, match="weights_sha256"):
        costmodel.load_model(directory)


@pytest.mark.parametrize("change, message", [
    (lambda c: c.update(channels=["elevation"]), "feature_channels"),
    (lambda c: c["architecture"].update(id="my-own-net"), "unknown architecture id"),
    (lambda c: c["architecture"]["layers"].update(conv1=16), "needs"),
    (lambda c: c.update(window=4), "window"),
    (lambda c: c.pop("resolution"), "lacks field 'resolution'"),
    (lambda c: c.update(resolution="fine"), "wrong type"),
    (lambda c: c.update(format="keras"), "not a Terrex model card"),
    (lambda c: c["normalisation"].update(features="raw-elevation"), "feature definition"),
    (lambda c: c.update(lineage={"teacher": {}, "frozen_layers": 4,
                                 "adapter": {"from": ["x"], "to": ["elevation.dx"]}}), "adapter"),
])
def test_a_card_that_does_not_match_is_refused(saved, change, message):
    _, directory = saved
    card = json.loads((directory / CARD_FILE).read_text())
    change(card)
    (directory / CARD_FILE).write_text(json.dumps(card))
    with pytest.raises(ModelError, match=message):
        costmodel.load_model(directory)


def test_weights_of_another_architecture_are_refused_even_when_the_hash_matches(saved):
    model, directory = saved
    tensors = {name: t.clone() for name, t in model.network.state_dict().items()}
    tensors["extra.weight"] = torch.zeros(3)
    del tensors["body.dense2.bias"]
    data = save_safetensors(tensors)
    (directory / WEIGHTS_FILE).write_bytes(data)
    card = json.loads((directory / CARD_FILE).read_text())
    card["weights_sha256"] = sha256(data)
    (directory / CARD_FILE).write_text(json.dumps(card))
    with pytest.raises(ModelError, match=r"missing \['body.dense2.bias'\], unexpected \['extra.weight'\]"):
        costmodel.load_model(directory)


def test_non_finite_weights_are_refused(saved):
    model, directory = saved
    tensors = {name: t.clone() for name, t in model.network.state_dict().items()}
    tensors["body.conv1.weight"][0, 0, 0, 0] = float("nan")
    data = save_safetensors(tensors)
    card = json.loads((directory / CARD_FILE).read_text())
    card["weights_sha256"] = sha256(data)
    with pytest.raises(ModelError, match="non-finite"):
        CostModel.from_bytes(data, card)


def test_missing_files_and_broken_json_are_clear_errors(saved, tmp_path):
    _, directory = saved
    with pytest.raises(ModelError, match="not a model directory"):
        costmodel.load_model(tmp_path / "nowhere")
    (directory / CARD_FILE).write_text("{not json")
    with pytest.raises(ModelError, match="not valid JSON"):
        costmodel.load_model(directory)
    (directory / CARD_FILE).unlink()
    with pytest.raises(ModelError, match="missing card.json"):
        costmodel.load_model(directory)


def test_a_map_that_does_not_fit_the_card_is_refused(saved):
    model, _ = saved
    terrain = random_map((20, 20), CHANNELS)
    no_colour = TerrainMap({"elevation": terrain.layer("elevation")}, 0.075)
    with pytest.raises(ModelError, match="needs map layer\\(s\\) a, b"):
        model.costmap(no_colour)
    coarse = TerrainMap(terrain.layers, 0.1)
    with pytest.raises(ModelError, match="resolution 0.1 m"):
        model.costmap(coarse)
    with pytest.raises(ModelError, match="resolution"):
        model.score_cells(coarse, np.array([5]), np.array([5]))
    close_enough = TerrainMap(terrain.layers, 0.075 * (1 + 1e-5))
    assert np.isfinite(model.costmap(close_enough)).any()
