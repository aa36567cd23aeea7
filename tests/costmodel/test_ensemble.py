"""Ensembles: members in parallel processes, mean and σ costmaps, the artifact, out-of-range flags."""

from __future__ import annotations

import numpy as np
import pytest
import torch
from tests.testkit.synthetic import synthetic_run

import costmodel
from costmodel.model.coverage import out_of_range
from costmodel.learn.ensembles import train_ensemble
from costmodel.model.ensemble import sigma
from costmodel.model.members import member_models
from costmodel.model.predictions import pose_predictions, pose_predictions_sigma
from costmodel.core.errors import ModelError, TerrexError
from costmodel.model.network import ARCHITECTURE_ID

# ensembles of the thesis network (scarab2's default for velocity is heading-aware: those are
# test_ensemble_heading.py's)
THESIS = {"architecture_id": ARCHITECTURE_ID}


@pytest.fixture(scope="module")
def runs():
    return [synthetic_run(seed, size=40, poses=200) for seed in range(5)]


@pytest.fixture(scope="module")
def ensemble(runs):
    return train_ensemble(runs[:4], members=3, workers=1, robot="scarab2", cost="velocity", epochs=3, seed=7, **THESIS)


def test_members_are_trainings_with_consecutive_seeds_and_their_own_validation(runs, ensemble):
    card = ensemble.card
    assert ensemble.members == 3 and card["ensemble"]["seeds"] == [7, 8, 9]
    alone = costmodel.train(runs[:4], robot="scarab2", cost="velocity", epochs=3, seed=8, **THESIS)
    member = member_models(ensemble)[1]
    assert all(torch.equal(a, b) for a, b in zip(member.network.state_dict().values(),
                                                 alone.network.state_dict().values()))
    # every member validated on other held-out runs; the floor is their RMS validation error
    rmses = [v["rmse"] for v in card["ensemble"]["member_validation"]]
    assert card["ensemble"]["sigma_floor"] == pytest.approx(np.sqrt(np.mean(np.square(rmses))))
    assert len(card["datasets"]) == 4 and {d["role"] for d in card["datasets"]} == {"train"}


SMALL = dict(robot="scarab2", cost="velocity", epochs=1, seed=0)   # two members of 1 epoch on 3 runs


@pytest.fixture(scope="module")
def inline(runs):
    """The SMALL ensemble trained in this process: what every other way of training it must equal."""
    return train_ensemble(runs[:3], members=2, workers=1, **SMALL)


def test_parallel_members_equal_members_trained_in_this_process(runs, inline):
    seen = []
    parallel = train_ensemble(runs[:3], members=2, workers=2, progress=seen.append, **SMALL)
    assert inline.card["weights_sha256"] == parallel.card["weights_sha256"]
    assert sorted(entry["member"] for entry in seen) == [0, 1]


def test_a_parallel_training_map_trains_the_members_as_its_tasks(runs, inline):
    from costmodel.learn.parallel import Sequential, use_training_map

    class Cluster(Sequential):          # a stand-in for Ray's map: records the tasks it ran
        parallel = True
        tasks: list = []

        def map(self, fn, shared, items, on_done=None):
            self.tasks.extend(items)
            return super().map(fn, shared, items, on_done)

    seen = []
    with use_training_map(Cluster()) as cluster:
        mapped = train_ensemble(runs[:3], members=2, progress=seen.append, **SMALL)
    assert cluster.tasks == [0, 1] and inline.card["weights_sha256"] == mapped.card["weights_sha256"]
    assert [entry["member"] for entry in seen] == [0, 1] and all(entry["epoch"] == 1 for entry in seen)


def test_mean_and_sigma_layers_and_the_artifact(runs, ensemble, tmp_path):
    terrain = runs[4].map
    layers = ensemble.costmap_layers(terrain)
    members = np.stack([member.costmap(terrain) for member in member_models(ensemble)])
    np.testing.assert_allclose(layers["mean"], members.mean(axis=0), rtol=1e-5)
    np.testing.assert_allclose(layers["sigma"], sigma(members, ensemble.card["ensemble"]["sigma_floor"]), rtol=1e-5)
    assert np.array_equal(np.isnan(layers["mean"]), np.isnan(layers["sigma"]))
    np.testing.assert_array_equal(ensemble.costmap(terrain), layers["mean"])
    # one file of weights; loading checks the card against them
    again = costmodel.load_model(ensemble.save(tmp_path / "e"))
    assert again.members == 3
    np.testing.assert_array_equal(again.costmap(terrain), layers["mean"])
    rows, cols = runs[4].pose_cells()
    mean, spread = pose_predictions_sigma(again, runs[4])
    np.testing.assert_allclose(mean, layers["mean"][rows, cols], rtol=1e-5)
    np.testing.assert_allclose(spread, layers["sigma"][rows, cols], rtol=1e-5)
    np.testing.assert_allclose(pose_predictions(again, runs[4]), mean, rtol=1e-5)
    assert "sigma" not in costmodel.train(runs[:2], robot="scarab2", cost="velocity", epochs=1,
                                          **THESIS).costmap_layers(terrain)
    card = again.card
    for bad in ({"members": 1, "sigma_floor": 0.1}, {"members": 65, "sigma_floor": 0.1},
                {"members": 3, "sigma_floor": -1.0}, {"members": 3}):
        with pytest.raises(ModelError, match="ensemble"):
            costmodel.CostModel.from_bytes((tmp_path / "e" / "model.safetensors").read_bytes(),
                                           {**card, "ensemble": bad})


def test_bad_ensemble_requests_are_clear_errors(runs):
    with pytest.raises(TerrexError, match="at least 2 members"):
        train_ensemble(runs[:2], members=1, robot="scarab2", cost="velocity", epochs=1)
    with pytest.raises(TerrexError, match="val_runs"):
        train_ensemble(runs[:2], members=2, robot="scarab2", cost="velocity", epochs=1, val_runs=runs[2:3])


def test_out_of_range_flags_windows_unlike_any_training_window(runs, ensemble):
    terrain = runs[4].map
    flags = out_of_range(ensemble, terrain)
    ranges = ensemble.card["training"]["feature_range"]
    assert set(ranges) == {"elevation.dx", "elevation.dy", "elevation.dxy", "a", "b"}
    steep = costmodel.TerrainMap({**terrain.layers, "elevation": terrain.layer("elevation") * 100}, terrain.resolution)
    steep_flags = out_of_range(ensemble, steep)
    scored = np.isfinite(ensemble.costmap(terrain))
    assert steep_flags[scored].mean() > 0.95 and flags[scored].mean() < steep_flags[scored].mean()
    assert not steep_flags[~scored].any() or not np.isfinite(ensemble.costmap(steep))[~scored].any()


def test_out_of_range_of_a_robot_frame_model_is_rotation_invariant(runs):
    # an odd window: a quarter turn maps every window onto a window (even ones sit off-centre)
    model = costmodel.train(runs[:2], robot="scarab2", cost="velocity", epochs=1, window=7, window_frame="robot",
                            window_ahead=2)
    terrain = runs[4].map
    turned = costmodel.TerrainMap({name: np.ascontiguousarray(np.rot90(layer)) for name, layer in terrain.layers.items()},
                                  terrain.resolution)
    flags, turned_flags = out_of_range(model, terrain), out_of_range(model, turned)
    # a quarter turn of the map turns the flags with it: nothing depends on the map's axes
    np.testing.assert_array_equal(np.rot90(flags)[1:-1, 1:-1], turned_flags[1:-1, 1:-1])
    assert model.card["training"]["augmentation"] == "mirror_y"
