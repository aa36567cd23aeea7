"""Training terrex-residual-v1 (costmodel.learn.residual): the linear part fitted on the runs as
given, the network on the shifted residual (so the card's metrics are the whole model's), the
datasets the runs themselves, ensembles sharing the linear part, and what it refuses."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest
from tests.testkit.synthetic import synthetic_run

from costmodel.core.errors import TerrexError
from costmodel.learn.cards import run_digest
from costmodel.learn.ensembles import train_ensemble
from costmodel.learn.metrics import rmse
from costmodel.learn.residual import fit_linear_head
from costmodel.learn.training import train
from costmodel.model.loading import load_model
from costmodel.model.linear_head import RESIDUAL_ID
from costmodel.model.predictions import pose_predictions
from costmodel.model.residual import ResidualModel

pytestmark = pytest.mark.slow  # small trainings (about 1 s each)


def with_angle_cost(run):
    """The run with a heading-dependent ``angle`` cost: 1 + 3 |rise per metre along the heading|."""
    gy, gx = np.gradient(np.asarray(run.map.layer("elevation"), dtype=np.float64), run.map.resolution)
    rows, cols = run.pose_cells()
    yaw = run.trajectory.yaw
    along = np.abs(gx[rows, cols] * np.cos(yaw) + gy[rows, cols] * np.sin(yaw))
    return dataclasses.replace(run, costs={"angle": (1.0 + 3.0 * along).astype(np.float64)})


@pytest.fixture(scope="module")
def runs():
    return [with_angle_cost(synthetic_run(seed, robot="spot", size=48, poses=300)) for seed in range(3)]


@pytest.fixture(scope="module")
def trained(runs):
    return train(runs, robot="spot", cost="angle", epochs=2, architecture_id=RESIDUAL_ID, seed=1)


def test_training_fits_the_linear_part_then_the_network_on_what_it_leaves(runs, trained, tmp_path):
    assert isinstance(trained, ResidualModel)
    card = trained.card
    assert card["architecture"]["id"] == RESIDUAL_ID and card["window_frame"] == "map" and card["headings"] == 16
    assert trained.head == fit_linear_head(runs, "angle", (1.1, 0.5))        # on every run given
    assert {entry["sha256"] for entry in card["datasets"]} == {run_digest(run) for run in runs}
    # the network's validation RMSE on the shifted residual is the whole model's on the costs
    held = {entry["sha256"] for entry in card["datasets"] if entry["role"] == "val"}
    val_runs = [run for run in runs if run_digest(run) in held]
    predicted = np.concatenate([pose_predictions(trained, run) for run in val_runs])
    measured = np.concatenate([run.cost("angle") for run in val_runs])
    scored = np.isfinite(predicted)
    assert scored.sum() > 50
    assert rmse(predicted[scored], measured[scored]) == pytest.approx(card["metrics"]["val"]["rmse"], rel=1e-4)
    # the heading reaches the costs through the linear part
    run = val_runs[0]
    rows, cols = run.pose_cells()
    turned = trained.score_cells(run.map, rows, cols, run.trajectory.yaw + np.pi / 2)
    assert not np.allclose(predicted[:rows.size][scored[:rows.size]], turned[scored[:rows.size]])
    loaded = load_model(trained.save(tmp_path / "model"))
    assert isinstance(loaded, ResidualModel)
    np.testing.assert_array_equal(loaded.costmap(run.map, heading="all"), trained.costmap(run.map, heading="all"))


def test_an_ensembles_members_share_the_linear_part(runs):
    ensemble = train_ensemble(runs, members=2, workers=1, robot="spot", cost="angle", epochs=1,
                              architecture_id=RESIDUAL_ID)
    assert isinstance(ensemble, ResidualModel) and ensemble.members == 2
    assert ensemble.head == fit_linear_head(runs, "angle", (1.1, 0.5))
    assert ensemble.costmap(runs[0].map, layer="sigma").shape == runs[0].map.shape


def test_what_a_residual_training_refuses(runs):
    with pytest.raises(TerrexError, match="window_frame must be 'map'"):
        train(runs, robot="spot", cost="angle", epochs=1, architecture_id=RESIDUAL_ID, window_frame="robot")
