"""The heading-aware model in the one scoring path and in training: ``score()`` and planning
take it as they take a ``CostModel``, ``costmodel.train`` builds it (each pose at its own yaw),
the fall-back folds into its head exactly, and the thesis protocols and the traversability
classifier keep ``terrex-cnn-v1`` whatever a robot's default."""

from __future__ import annotations

import numpy as np
import pytest
import torch
from tests.testkit.heading import CHANNELS, random_heading_model, random_map
from tests.testkit.synthetic import synthetic_run

from costmodel.core.errors import ModelError, TerrexError
from costmodel.core.resample import resample
from costmodel.core.robots import get_robot
from costmodel.learn import architectures as architectures_module
from costmodel.learn.cards import run_digest
from costmodel.learn.fallback import constant_network, shrink_network
from costmodel.learn.metrics import heading_inputs, network_predictions, rmse, sample_predictions
from costmodel.learn.recipe import ARCHITECTURE_IDS
from costmodel.learn.training import train, train_cost_model
from costmodel.model.cost_model import CostModel
from costmodel.model.derived import RELIEF
from costmodel.model.loading import load_model
from costmodel.model.costmaps import planning_costmap, score
from costmodel.model.fourier import FOURIER_ID
from costmodel.model.heading_model import HeadingModel
from costmodel.model.linear_head import RESIDUAL_ID
from costmodel.model.network import ARCHITECTURE_ID
from costmodel.model.predictions import pose_predictions
from costmodel.model.samples import extract_samples


def test_score_takes_the_heading_model_like_any_model():
    model = random_heading_model(headings=8)
    terrain = random_map((44, 52))
    every = score(model, terrain, heading="all")
    assert every.headings == 8 and every.mean.shape == (8, 44, 52) and every.sigma is None
    np.testing.assert_array_equal(every.mean, model.costmap(terrain, heading="all"))
    np.testing.assert_allclose(score(model, terrain, heading=3).mean, every.mean[3], rtol=1e-6)   # one bin: its own conv
    least = score(model, terrain).mean
    np.testing.assert_allclose(least, every.mean.min(axis=0), rtol=1e-6)   # a cell is scored in every bin or none
    np.testing.assert_allclose(every.least["mean"], least, rtol=1e-6)
    assert np.isfinite(least).sum() > 0.3 * least.size and np.isnan(least).any()
    planned = planning_costmap(model, terrain)
    assert planned.heading == "all" and planned.mean.shape == (8, 44, 52)
    with pytest.raises(ModelError, match="sigma"):
        score(model, terrain, layers=("sigma",))
    with pytest.raises(ModelError, match="heading"):
        score(model, terrain, heading=8)
    coarse = resample(terrain, 0.1)             # another grid: scored at the model's, moved back
    back = score(model, coarse, resample_back=True)
    assert back.resampled and back.on_map_grid and back.mean.shape == coarse.shape


@pytest.mark.parametrize("readout", [(), (0.025, 0.05, 0.1)], ids=["map_layers", "relief_readout"])
def test_shrinking_and_the_constant_fold_into_the_heading_head_exactly(readout):
    """z → z₀ + α (z − z₀) folded into dense2 (with the relief readout: its extra inputs' weights too)."""
    model = random_heading_model(channels=["elevation", "a", "b", RELIEF] if readout else CHANNELS,
                                 relief_readout=readout)
    network = model.network
    rng = np.random.default_rng(3)
    x = torch.from_numpy(rng.normal(size=(40, len(network.input_channels), 13, 13)).astype(np.float32))
    basis = heading_inputs(network, rng.uniform(-np.pi, np.pi, 40))
    before = network_predictions(network, x, basis, raw=True).astype(np.float64)
    level, alpha = 1.7, 0.35
    z0 = network.architecture.raw_log_cost(level)
    shrink_network(network, level, alpha)
    after = network_predictions(network, x, basis, raw=True)
    np.testing.assert_allclose(after, z0 + alpha * (before - z0), rtol=1e-5, atol=1e-5)
    constant_network(network, level)
    np.testing.assert_allclose(network_predictions(network, x, basis), level, rtol=1e-5)


@pytest.fixture(scope="module")
def runs():
    return [synthetic_run(seed, size=48, poses=300) for seed in range(3)]


@pytest.fixture(scope="module")
def trained(runs):
    return train(runs, robot="scarab2", cost="velocity", epochs=2, architecture_id=FOURIER_ID, seed=4)


def test_training_builds_the_heading_model_at_each_poses_yaw(runs, trained, tmp_path):
    assert isinstance(trained, HeadingModel)
    card = trained.card
    assert card["architecture"]["id"] == FOURIER_ID and card["window_frame"] == "map"
    reach = card["architecture"]["layers"]["reach"]
    assert trained.window == 8 + 2 * reach              # scarab2's footprint window, widened by the reach
    assert card["training"]["epochs_run"] == 2
    # the card's metrics are the network at each validation pose's own yaw
    held = {entry["sha256"] for entry in card["datasets"] if entry["role"] == "val"}
    val_runs = [run for run in runs if run_digest(run) in held]
    assert len(val_runs) == 1
    samples = extract_samples(val_runs, channels=trained.channels, window=trained.window, cost="velocity",
                              max_unknown_fraction=trained.max_unknown_fraction)
    predicted = sample_predictions(trained.network, samples)
    assert rmse(predicted, samples.costs) == pytest.approx(card["metrics"]["val"]["rmse"], rel=1e-6)
    turned = np.array(samples.yaw) + np.pi / 2
    shifted = sample_predictions(trained.network, type(samples)(**{**samples.__dict__, "yaw": turned}))
    assert not np.allclose(predicted, shifted)          # the yaw reaches the costs
    # ... and what pose_predictions (evaluation, terrex eval) gives at the run's yaws
    folder = trained.save(tmp_path / "model")
    loaded = load_model(folder)
    assert isinstance(loaded, HeadingModel)
    on_run = pose_predictions(loaded, val_runs[0])
    scored = np.isfinite(on_run)
    assert scored.sum() > 50
    rows, cols = val_runs[0].pose_cells()
    np.testing.assert_allclose(on_run[scored], loaded.score_cells(val_runs[0].map, rows[scored], cols[scored],
                                                                  val_runs[0].trajectory.yaw[scored]))


@pytest.mark.slow  # small trainings of two kinds (about 1 s)
def test_protocols_keep_the_thesis_network_and_classifiers_too(runs):
    assert architectures_module.default_architecture(get_robot("scarab2"), "velocity") == FOURIER_ID
    assert architectures_module.default_architecture(get_robot("scarab2"), "difference") == ARCHITECTURE_ID
    assert architectures_module.default_architecture(get_robot("spot"), "angle") == RESIDUAL_ID   # round 7
    assert isinstance(train(runs, robot="scarab2", cost="velocity", epochs=1), HeadingModel)   # the default
    model = train_cost_model(runs, what="the protocols' models", robot="scarab2", cost="velocity", epochs=1)
    assert isinstance(model, CostModel) and model.card["architecture"]["id"] == ARCHITECTURE_ID
    with pytest.raises(TerrexError, match="the protocols' models are built of terrex-cnn-v1"):
        train_cost_model(runs, what="the protocols' models", robot="scarab2", cost="velocity", epochs=1,
                         architecture_id=FOURIER_ID)
    classifier = train(runs, robot="scarab2", cost="traversable", epochs=1)
    assert classifier.card["architecture"]["id"] == ARCHITECTURE_ID


@pytest.mark.parametrize("options,message", [
    ({"architecture_id": "terrex-cnn-v9"}, "unknown architecture"),
    ({"architecture_id": FOURIER_ID, "window_frame": "robot", "window_ahead": 2}, "window_frame must be 'map'"),
    ({"architecture_id": FOURIER_ID, "window": 9}, "at least 12 cells"),
    ({"architecture_id": FOURIER_ID, "architecture": {"harmonics": 17}}, "harmonics"),
])
def test_training_options_that_do_not_fit_are_clear_errors(runs, options, message):
    with pytest.raises(TerrexError, match=message):
        train(runs, robot="scarab2", cost="velocity", epochs=1, **options)


def test_the_recipe_names_the_architectures_the_networks_have():
    assert ARCHITECTURE_IDS == (ARCHITECTURE_ID, FOURIER_ID, RESIDUAL_ID)
