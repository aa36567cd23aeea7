"""A traversability classifier's logistic stack (costmodel.model.stacked, costmodel.learn.stacking):
the same P per pose and per costmap cell, the card's stack round trip, old cards, bad stacks, and
the choice on the members' out-of-fold poses."""

from __future__ import annotations

import json

import numpy as np
import pytest
from scipy.special import expit
from tests.testkit.heading import random_map
from tests.testkit.stacked import random_classifier, stack_head

from costmodel.core.errors import ModelError
from costmodel.learn.classify import probability
from costmodel.learn.stacking import PLATT, StackPoses, candidates_for, choose_stack
from costmodel.model.cost_model import CostModel
from costmodel.model.heading_features import FEATURES
from costmodel.model.heading_model import HeadingModel
from costmodel.model.loading import load_model
from costmodel.model.oriented import bin_heading
from costmodel.model.stacked import StackedClassifier, network_score, stacked

HEADING_WEIGHTS = {"pitch_slope": 0.8, "roughness": 12.0, "step_up": 6.0, "step_down": -4.0, "twist": 2.0}


def cells(terrain, count: int, seed: int = 0) -> tuple[np.ndarray, np.ndarray]:
    rng = np.random.default_rng(seed)
    return rng.integers(0, terrain.shape[0], count), rng.integers(0, terrain.shape[1], count)


@pytest.mark.parametrize("kind, frame, members", [("fourier", "map", 1), ("fourier", "map", 2),
                                                   ("cnn", "robot", 2)])
def test_each_costmap_bin_is_the_pose_probability_at_its_heading(kind, frame, members):
    model = stacked(random_classifier(kind, frame=frame, members=members), stack_head(HEADING_WEIGHTS), {})
    terrain = random_map((44, 48))
    layers = model.costmap_layers(terrain, heading="all")
    rows, cols = cells(terrain, 240)
    k = np.arange(rows.size) % model.headings
    yaw = np.array([bin_heading(int(b), model.headings) for b in k])
    pose = model.score_cells(terrain, rows, cols, yaw)
    dense = layers["mean"][k, rows, cols]
    scored = np.isfinite(pose)
    assert scored.sum() > 60 and np.array_equal(scored, np.isfinite(dense))
    np.testing.assert_allclose(dense[scored], pose[scored], rtol=1e-4, atol=1e-6)
    if members > 1:   # σ: the members' stacked P at the pose
        spread = model.member_cells(terrain, rows, cols, yaw).std(axis=0, ddof=1)
        np.testing.assert_allclose(layers["sigma"][k, rows, cols][scored], spread[scored], rtol=1e-4, atol=1e-6)
    # the P is the stack of the network's own P and the features (not the network's P as it is)
    plain = model.base.score_cells(terrain, rows, cols, yaw)
    assert np.nanmax(np.abs(plain - pose)) > 0.05
    least = model.costmap(terrain)
    np.testing.assert_array_equal(least, np.where(np.isfinite(layers["mean"]).any(axis=0),
                                                  np.nanmin(np.where(np.isfinite(layers["mean"]), layers["mean"],
                                                                     np.inf), axis=0), np.nan))
    np.testing.assert_allclose(model.costmap(terrain, heading=3), layers["mean"][3], rtol=1e-5)


def test_a_heading_free_stack_keeps_a_map_frame_network_one_bin():
    model = stacked(random_classifier("cnn"), stack_head({"roughness": 20.0}), {})
    terrain = random_map((48, 52))
    rows, cols = cells(terrain, 200)
    costmap = model.costmap(terrain, heading="all")
    assert costmap.shape == (1, *terrain.shape)
    pose = model.score_cells(terrain, rows, cols)         # no yaw: the stack does not depend on it
    scored = np.isfinite(pose)
    np.testing.assert_allclose(costmap[0, rows, cols][scored], pose[scored], rtol=1e-4, atol=1e-6)
    plain = model.base.score_cells(terrain, rows, cols)
    z = network_score(plain[scored].astype(np.float64))
    assert np.all(pose[scored] != plain[scored]) and np.isfinite(z).all()


def test_the_card_holds_the_stack_as_data_and_round_trips(tmp_path):
    head = stack_head(HEADING_WEIGHTS, score_weight=0.9, intercept=0.25)
    model = stacked(random_classifier("fourier", members=2), head, {"chosen": "stack"})
    folder = model.save(tmp_path / "stacked")
    card = json.loads((folder / "card.json").read_text())
    assert card["stack"] == head.to_dict() and card["stack"]["linear"]["names"] == list(FEATURES)
    assert card["training"]["calibration"]["stack"] == {"chosen": "stack"}
    loaded = load_model(folder)
    assert isinstance(loaded, StackedClassifier) and loaded.head == head and loaded.members == 2
    again = StackedClassifier.from_bytes((folder / "model.safetensors").read_bytes(), card)
    terrain = random_map((40, 44))
    np.testing.assert_array_equal(loaded.costmap(terrain), model.costmap(terrain))
    np.testing.assert_array_equal(again.costmap(terrain, heading="all"), model.costmap(terrain, heading="all"))


@pytest.mark.parametrize("kind, expected", [("fourier", HeadingModel), ("cnn", CostModel)])
def test_a_card_without_a_stack_loads_as_its_network(tmp_path, kind, expected):
    model = random_classifier(kind)
    loaded = load_model(model.save(tmp_path / kind))
    assert type(loaded) is expected
    terrain = random_map((40, 44))
    np.testing.assert_array_equal(loaded.costmap(terrain), model.costmap(terrain))


def stacked_card(**changes) -> dict:
    card = stacked(random_classifier("fourier"), stack_head(HEADING_WEIGHTS), {}).card
    for path, value in changes.items():
        block = card
        *parents, key = path.split(".")
        for name in parents:
            block = block[name]
        block[key] = value
    return card


@pytest.mark.parametrize("changes, message", [
    ({"stack.id": "terrex-stack-v9"}, "must be a 'terrex-stack-v1' block"),
    ({"stack.score_weight": float("inf")}, "score_weight must be a finite number"),
    ({"stack.score_weight": True}, "score_weight must be a finite number"),
    ({"stack.linear.weights": [1.0]}, "stack: .*weights must be 9 finite numbers"),
    ({"stack.linear.level": 0.5}, "level must be 0"),
    ({"cost_method": "velocity"}, "calibrates a traversability classifier"),
])
def test_a_bad_stack_is_a_clear_model_error(changes, message):
    model = random_classifier("fourier")
    with pytest.raises(ModelError, match=message):
        StackedClassifier(model.network, stacked_card(**changes))


def test_a_one_bin_network_refuses_heading_dependent_weights():
    model = random_classifier("cnn")
    with pytest.raises(ModelError, match="one heading bin: its stack may weigh only roughness"):
        stacked(model, stack_head(HEADING_WEIGHTS), {})
    assert candidates_for(1) == [PLATT, "stack_roughness"]
    assert candidates_for(16) == [PLATT, "stack_roughness", "stack"]


def poses(rng: np.random.Generator, terrain: str, weight: float, n: int = 600) -> StackPoses:
    """Out-of-fold poses on one terrain: the network's score z sees half of the truth; the label
    depends on the roughness by ``weight`` beyond it."""
    features = np.abs(rng.normal(0.0, 1.0, (n, len(FEATURES))))
    truth = rng.normal(-0.5, 1.0, n)
    rough = features[:, FEATURES.index("roughness")]
    y = (rng.uniform(size=n) < expit(truth + weight * (rough - 0.8))).astype(float)
    return StackPoses(np.log(np.arctanh(probability(0.5 * truth - 1.0))), features, y, np.full(n, terrain, dtype=object))


def test_the_stack_is_chosen_where_a_feature_says_what_the_score_does_not():
    rng = np.random.default_rng(0)
    parts = [poses(rng, "a", 3.0), poses(rng, "b", 3.0), poses(rng, "c", 3.0)]
    head, record = choose_stack(parts, 16, (0.55, 0.55))
    assert record["chosen"] in ("stack_roughness", "stack") and head is not None
    assert record["left_out_brier"][record["chosen"]] < record["left_out_brier"][PLATT]
    assert record["val_poses"] == 1800 and record["val_terrains"] == 3
    assert head.linear.weights[FEATURES.index("roughness")] > 1.0


def test_platt_is_kept_where_the_features_add_nothing_or_one_terrain_cannot_say():
    rng = np.random.default_rng(1)
    noise = [poses(rng, name, 0.0) for name in "abcd"]
    head, record = choose_stack(noise, 1, (0.55, 0.55))
    assert set(record["left_out_brier"]) == {PLATT, "stack_roughness"}
    assert head is None or record["left_out_brier"][record["chosen"]] <= record["left_out_brier"][PLATT]
    head, record = choose_stack([poses(rng, "a", 3.0)], 16, (0.55, 0.55))
    assert head is None and record["chosen"] == PLATT and record["left_out_brier"][PLATT] is None


def test_a_near_constant_score_gives_no_stack_a_card_cannot_hold():
    # a network that has not learnt (its score the same but for rounding) unstandardises to a
    # weight beyond the card's bounds: that stack is passed over for the next (here Platt)
    rng = np.random.default_rng(2)
    parts = [poses(rng, name, 3.0) for name in "abc"]
    flat = [StackPoses(np.full(part.z.size, -1.0) + rng.normal(0, 1e-9, part.z.size), part.features, part.y,
                       part.terrain) for part in parts]
    head, record = choose_stack(flat, 16, (0.55, 0.55))
    assert min(record["left_out_brier"]["stack"], record["left_out_brier"]["stack_roughness"]) < \
        record["left_out_brier"][PLATT]          # the stacks score better (the roughness carries the label) …
    assert head is None and record["chosen"] == PLATT    # … but neither fits in a card
