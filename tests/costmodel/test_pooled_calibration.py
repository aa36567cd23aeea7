"""One calibration for a traversability ensemble's members, fitted on their pooled out-of-fold
poses (costmodel.learn.pooled_calibration): its choice against each member's own by leaving a
validation terrain out, and the map folded into the members' saved networks."""

from __future__ import annotations

import copy

import numpy as np
import pytest

from costmodel.core.traversability import TRAVERSABLE
from costmodel.learn.classify import probability
from costmodel.learn.metrics import ece
from costmodel.learn.pooled_calibration import OutOfFold, calibrate_pooled, cross_validated, out_of_fold


def member(rng: np.random.Generator, terrains: list[str], scale: float, offsets: dict[str, float]) -> OutOfFold:
    """A member's out-of-fold scores on its validation ``terrains``: labels drawn from the true
    score (shifted by each terrain's own ``offsets``), the member's z ``scale`` × the true score."""
    z, y, where = [], [], []
    for terrain in terrains:
        truth = rng.normal(-0.5, 0.8, 400)
        y.append((rng.uniform(size=truth.size) < probability(truth + offsets[terrain])).astype(float))
        z.append(scale * truth)
        where.append(np.full(truth.size, terrain))
    return OutOfFold(np.concatenate(z), np.concatenate(y), np.concatenate(where))


def test_pooling_wins_where_each_member_calibrates_on_few_terrains_of_different_rates():
    # every terrain sticks more or less often than the network can see: a member's own map,
    # fitted on its two terrains, carries their rate; one map over four terrains averages them
    rng = np.random.default_rng(0)
    offsets = {"a": 0.9, "b": -0.8, "c": 0.6, "d": -0.7}
    parts = [member(rng, ["a", "b"], 1.0, offsets), member(rng, ["c", "d"], 1.0, offsets)]
    found = cross_validated(parts)
    assert found["better"] == "pooled"
    assert found["pooled"]["brier"] < found["member"]["brier"] and found["pooled"]["ece"] < found["member"]["ece"]
    assert found["poses"] == 4 * 400


def test_each_members_own_map_wins_where_the_members_differ_in_scale():
    # one network three times too sharp, the other three times too flat, terrains alike: no one
    # map fits both, each member's own does
    rng = np.random.default_rng(1)
    offsets = dict.fromkeys("abcd", 0.0)
    parts = [member(rng, ["a", "b"], 3.0, offsets), member(rng, ["c", "d"], 1 / 3, offsets)]
    assert cross_validated(parts)["better"] == "member"


@pytest.mark.slow  # two classifier trainings (one epoch each) and pose scoring: seconds
def test_the_pooled_map_folds_into_the_members_and_calibrates_their_mean_out_of_fold(sim_run_files, tmp_path):
    from costmodel import read_run, train
    from costmodel.learn.classify import fold_calibration
    from costmodel.model.loading import load_model
    from costmodel.model.predictions import pose_predictions

    runs = [read_run(p) for p in sim_run_files["scarab2"]]
    # each member trains on one run, uncalibrated (no validation runs); the other run is its
    # out-of-fold data: pooled, every pose, each scored by a member that did not train on it
    members = [train(runs[k:k + 1], val_runs=[], robot="scarab2", cost=TRAVERSABLE, epochs=1, seed=k,
                     average_cells=True, architecture_id="terrex-cnn-v1") for k in (0, 1)]
    held = [runs[1:], runs[:1]]
    parts = [out_of_fold(model, val) for model, val in zip(members, held)]
    # a member calibrated on its own (here a map set by hand) gives the same uncalibrated scores
    card, network = members[0].card, copy.deepcopy(members[0].network)
    fold_calibration(network, 1.7, -0.4)
    card["training"]["calibration"] = {"method": "platt", "temperature": 1.7, "shift": -0.4}
    own = type(members[0])(network, card)
    np.testing.assert_allclose(out_of_fold(own, held[0]).z, parts[0].z, rtol=1e-4, atol=1e-4)
    calibrated = calibrate_pooled([own, members[1]], parts)
    record = calibrated[0].card["training"]["calibration"]
    assert record["scope"] == "ensemble" and record["member"]["temperature"] == 1.7
    assert record["val_poses"] == sum(part.y.size for part in parts)
    for k, model in enumerate(calibrated):
        saved = load_model(model.save(tmp_path / f"member{k}"))      # the map is in the safetensors weights
        p = pose_predictions(saved, held[k][0])
        scored = np.isfinite(p) & np.isfinite(held[k][0].cost(TRAVERSABLE))
        np.testing.assert_allclose(p[scored], probability(parts[k].z / record["temperature"] + record["shift"]),
                                   rtol=1e-4, atol=1e-6)
    # the calibrated members on their out-of-fold poses against the uncalibrated ones
    y = np.concatenate([part.y for part in parts])
    raw = np.concatenate([probability(part.z) for part in parts])
    pooled = np.concatenate([probability(part.z / record["temperature"] + record["shift"]) for part in parts])
    assert ece(pooled, y) < ece(raw, y)
    assert record["val_ece_after"] == pytest.approx(ece(pooled, y))


@pytest.mark.slow  # a two-member classifier ensemble (one epoch each): seconds
def test_an_ensemble_calibrated_as_one_shares_its_map(sim_run_files):
    from costmodel import read_run
    from costmodel.learn.ensembles import train_ensemble
    from costmodel.model.members import member_models

    runs = [read_run(p) for p in sim_run_files["scarab2"]]
    model = train_ensemble(runs, members=2, workers=1, robot="scarab2", cost=TRAVERSABLE, epochs=1,
                           average_cells=True, architecture_id="terrex-cnn-v1", calibration_scope="ensemble")
    records = [member.card["training"]["calibration"] for member in member_models(model)]
    assert all(record["scope"] == "ensemble" for record in records)
    assert {(r["temperature"], r["shift"]) for r in records} == {(records[0]["temperature"], records[0]["shift"])}
    assert records[0]["member"]["method"] in ("platt", "none")     # the member's own fit, kept for the record


def test_an_unknown_calibration_scope_is_a_clear_error():
    import torch

    from costmodel.core.errors import TerrexError
    from costmodel.learn.classify import calibrate

    with pytest.raises(TerrexError, match="unknown calibration scope 'fold'"):
        calibrate(torch.nn.Linear(1, 1), None, "platt", "samples", "fold")  # type: ignore[arg-type]  # a stand-in network, never used
