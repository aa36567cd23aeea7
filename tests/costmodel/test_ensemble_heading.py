"""Ensembles of heading-aware members (``terrex-fourier-v1``): one ``HeadingModel`` whose mean
and σ are per heading bin (``costmodel.model.ensemble``), the same at single poses, in every
heading selection and through the artifact; members of two architectures do not mix."""

from __future__ import annotations

import numpy as np
import pytest
from tests.testkit.synthetic import synthetic_run

import costmodel
from costmodel.core.errors import ModelError, TerrexError
from costmodel.learn.ensembles import train_ensemble
from costmodel.model.costmaps import planning_costmap, score
from costmodel.model.ensemble import sigma
from costmodel.model.fourier import FOURIER_ID
from costmodel.model.heading_model import HeadingModel
from costmodel.model.members import combine, member_models
from costmodel.model.network import ARCHITECTURE_ID
from costmodel.model.predictions import pose_predictions_sigma


@pytest.fixture(scope="module")
def runs():
    return [synthetic_run(seed, size=40, poses=200) for seed in range(4)]


@pytest.fixture(scope="module")
def ensemble(runs):
    return train_ensemble(runs[:3], members=3, workers=1, robot="scarab2", cost="velocity", epochs=2, seed=5,
                          architecture_id=FOURIER_ID)


@pytest.mark.slow  # three heading-aware members (about 2 s)
def test_sigma_per_heading_bin_and_every_selection(runs, ensemble, tmp_path):
    assert isinstance(ensemble, HeadingModel) and ensemble.members == 3
    assert ensemble.layer_names == ("mean", "sigma") and ensemble.card["ensemble"]["seeds"] == [5, 6, 7]
    terrain = runs[3].map
    every = ensemble.costmap_layers(terrain, heading="all", headings=8)
    members = np.stack([member.costmap(terrain, heading="all", headings=8) for member in member_models(ensemble)])
    floor = ensemble.card["ensemble"]["sigma_floor"]
    np.testing.assert_allclose(every["mean"], members.mean(axis=0), rtol=1e-5)
    np.testing.assert_allclose(every["sigma"], sigma(members, floor), rtol=1e-4)
    scored = np.isfinite(every["mean"][0])
    assert scored.sum() > 100 and np.array_equal(np.isfinite(every["sigma"]), np.isfinite(every["mean"]))
    assert not np.allclose(every["sigma"][0][scored], every["sigma"][4][scored])   # σ depends on the heading
    one = ensemble.costmap_layers(terrain, heading=3, headings=8)
    np.testing.assert_allclose(one["sigma"], every["sigma"][3], rtol=1e-5)
    least = ensemble.costmap_layers(terrain, heading="min", headings=8)
    k = np.argmin(np.where(np.isfinite(every["mean"]), every["mean"], np.inf), axis=0)
    np.testing.assert_allclose(least["mean"][scored], every["mean"].min(axis=0)[scored], rtol=1e-6)
    np.testing.assert_allclose(least["sigma"][scored], np.take_along_axis(every["sigma"], k[None], 0)[0][scored],
                               rtol=1e-6)
    # score(), planning, single poses and the artifact agree
    scored_map = score(ensemble, terrain, heading="all", layers=("mean", "sigma"))
    np.testing.assert_allclose(scored_map.sigma, ensemble.costmap(terrain, heading="all", layer="sigma"), rtol=1e-6)
    assert planning_costmap(ensemble, terrain).mean.shape == (ensemble.headings, *terrain.shape)
    loaded = costmodel.load_model(ensemble.save(tmp_path / "e"))
    assert isinstance(loaded, HeadingModel) and loaded.members == 3
    mean, spread = pose_predictions_sigma(loaded, runs[3])
    rows, cols = runs[3].pose_cells()
    yaw = runs[3].trajectory.yaw
    poses = np.stack([member.score_cells(terrain, rows, cols, yaw) for member in member_models(loaded)])
    np.testing.assert_allclose(mean, poses.mean(axis=0), rtol=1e-5)
    np.testing.assert_allclose(spread, sigma(poses, floor), rtol=1e-5)
    with pytest.raises(ModelError, match="ensemble of 3"):
        loaded.coefficient_map(terrain)


@pytest.mark.slow  # one member of each architecture (about 1 s)
def test_members_of_two_architectures_do_not_mix(runs, ensemble):
    thesis = costmodel.train(runs[:2], robot="scarab2", cost="velocity", epochs=1, architecture_id=ARCHITECTURE_ID)
    with pytest.raises(TerrexError, match="differ in|one architecture"):
        combine([member_models(ensemble)[0], thesis], seeds=[0, 1])
