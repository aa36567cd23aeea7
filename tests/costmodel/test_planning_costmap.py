"""`planning_costmap`: what `terrex plan --model` and the service plan on — every heading bin of a
heading-aware model, an ensemble's mean and σ from one pass of its networks."""

from __future__ import annotations

import numpy as np
import pytest
from tests.testkit.dense import random_map
from tests.testkit.oriented import oriented_model

from costmodel.core.terrain_map import TerrainMap
from costmodel.model import dense
from costmodel.model.costmaps import planning_costmap
from costmodel.model.members import combine
from costmodel.model.geometric import GeometricModel

CHANNELS = ["elevation"]


def ensemble_of(frame: str, members: int = 3):
    return combine([oriented_model(CHANNELS, 8, frame=frame, headings=4 if frame == "robot" else None, seed=seed)
                    for seed in range(members)], seeds=list(range(members)))


@pytest.fixture
def scoring_calls(monkeypatch):
    """How many times a member network has scored (windows of) a map: every DenseScorer.outputs call."""
    calls = []
    outputs = dense.DenseScorer.outputs

    def counted(self, *args, **kwargs):
        calls.append(1)
        return outputs(self, *args, **kwargs)

    monkeypatch.setattr(dense.DenseScorer, "outputs", counted)
    return calls


@pytest.mark.parametrize("frame", ["map", "robot"])
def test_an_ensemble_is_scored_once_for_mean_and_sigma(frame, scoring_calls):
    model = ensemble_of(frame)
    terrain = random_map((30, 34), CHANNELS, seed=1)
    heading = "all"               # planning_costmap asks for every bin (a map-frame model: its one)
    mean = model.costmap(terrain, heading=heading)
    one_pass = len(scoring_calls)
    sigma = model.costmap(terrain, heading=heading, layer="sigma")
    assert len(scoring_calls) == 2 * one_pass > 0
    del scoring_calls[:]

    planned = planning_costmap(model, terrain)
    assert len(scoring_calls) == one_pass, "planning_costmap scored the ensemble more than once"
    np.testing.assert_array_equal(planned.mean, mean)
    np.testing.assert_array_equal(planned.sigma, sigma)
    assert planned.mean.shape == ((4 if frame == "robot" else 1), 30, 34)
    assert np.isfinite(planned.sigma).any() and np.array_equal(np.isnan(planned.mean), np.isnan(planned.sigma))


def test_a_single_model_has_no_sigma_and_the_geometric_model_every_bin(scoring_calls):
    model = oriented_model(CHANNELS, 8, frame="robot", headings=4)
    terrain = random_map((24, 24), CHANNELS, seed=2)
    planned = planning_costmap(model, terrain)
    assert planned.sigma is None and len(scoring_calls) > 0
    np.testing.assert_array_equal(planned.mean, model.costmap(terrain, heading="all"))
    spot = GeometricModel("spot")
    rng = np.random.default_rng(3)
    ground = TerrainMap({"elevation": rng.normal(0.0, 0.05, (20, 20)).astype(np.float32)}, spot.resolution)
    geometric = planning_costmap(spot, ground)
    assert geometric.sigma is None and geometric.mean.shape == (spot.headings, 20, 20)
    np.testing.assert_array_equal(geometric.mean, spot.costmap(ground, heading="all"))
