"""Transfer with ``terrex-residual-v1`` (docs/transfer.md, "A residual teacher or student"): a Spot
residual teacher to a Scarab II and a Pioneer 3AT student (the linear part refitted on the
student's fit runs over its footprint and cost, the teacher's network transferred on the residual),
a thesis-network teacher to a Spot residual student, ``auto`` among residual candidates, the CLI,
the pairs that are refused, and ``evaluate`` of a residual model."""

from __future__ import annotations

import json

import numpy as np
import pytest
import torch

import costmodel
from app.cli.main import main
from costmodel.core.errors import TerrexError
from costmodel.core.robots import get_robot
from costmodel.io.h5files import write_run
from costmodel.learn.residual import fit_linear_head
from costmodel.learn.transfer import student_split
from costmodel.model.fourier import FOURIER_ID
from costmodel.model.linear_head import RESIDUAL_ID
from costmodel.model.network import ARCHITECTURE_ID
from costmodel.model.residual import ResidualModel
from tests.testkit.data import shared_data
from tests.testkit.simulated import sim_run

pytestmark = pytest.mark.slow  # small trainings (a second or more each)

FAST = {"batch_size": 64, "average_cells": True}


def sim_runs(robot: str, seeds: range) -> list:
    return [sim_run(robot, seed, 20.0) for seed in seeds]


@pytest.fixture(scope="module")
def spot_runs() -> list:
    return sim_runs("spot", range(300, 303))


@pytest.fixture(scope="module")
def scarab_runs() -> list:
    return sim_runs("scarab2", range(100, 103))


@pytest.fixture(scope="module")
def residual_teacher(spot_runs) -> ResidualModel:
    """Spot's default for its angle cost: terrex-residual-v1."""
    model = costmodel.train(spot_runs[:2], robot="spot", cost="angle", epochs=2, seed=0, val_runs=[], **FAST)
    assert isinstance(model, ResidualModel)
    return model


def check_student(student: ResidualModel, teacher, runs: list, robot: str, cost: str, tmp_path) -> None:
    """The student's linear part is the least-squares fit on its own fit runs (its footprint, its
    cost); its lineage names the teacher; it loads as what it is; its costmap bins equal single
    poses at each bin's heading."""
    assert isinstance(student, ResidualModel) and student.card["architecture"]["id"] == RESIDUAL_ID
    footprint = get_robot(robot).footprint
    fit_runs, _, _ = student_split(runs, 0.2, 0)
    assert student.head == fit_linear_head(fit_runs, cost, footprint)
    lineage = student.card["lineage"]
    assert lineage["teacher"]["architecture"] == teacher.card["architecture"]["id"]
    assert lineage["teacher"]["weights_sha256"] == teacher.card["weights_sha256"]
    assert lineage["linear"] == {"refit": True, "on": "the student's fit runs", "cost_method": cost,
                                 "footprint": list(footprint)}
    loaded = costmodel.load_model(student.save(tmp_path / "student"))
    assert isinstance(loaded, ResidualModel) and loaded.card["lineage"] == lineage and loaded.head == student.head
    terrain = runs[0].map
    every = loaded.costmap(terrain, heading="all", headings=8)
    rows, cols = np.nonzero(np.isfinite(every[0]))
    pick = np.random.default_rng(0).choice(rows.size, 100, replace=False)
    for k in (0, 3):
        np.testing.assert_allclose(every[k, rows[pick], cols[pick]],
                                   loaded.score_cells(terrain, rows[pick], cols[pick], 2 * np.pi * k / 8), rtol=1e-4)
    assert not np.allclose(every[0], every[2], equal_nan=True)     # the student's costs see the heading


def test_a_spot_residual_teacher_transfers_to_scarab2(residual_teacher, scarab_runs, tmp_path):
    before = {k: v.clone() for k, v in residual_teacher.network.state_dict().items()}
    student = costmodel.transfer(residual_teacher, scarab_runs, robot="scarab2", cost="slope", frozen=4, epochs=2,
                                 **FAST)
    check_student(student, residual_teacher, scarab_runs, "scarab2", "slope", tmp_path)
    numbers = {name: number for number, name, _ in student.network.layer_list()}
    after = student.network.state_dict()
    for key, tensor in after.items():
        if key.startswith("body.") and numbers[key.split(".")[1]] <= 4:
            assert torch.equal(tensor, before[key]), f"{key} of a frozen layer changed"
    assert student.card["lineage"]["adapter"]["to"] == ["elevation.dx", "elevation.dy", "elevation.dxy"]


def test_a_spot_residual_teacher_transfers_to_the_pioneer_on_another_cost(residual_teacher, tmp_path):
    """Angle → velocity on the public Pioneer runs (resampled to the teacher's grid): the linear
    part is refitted on the student's velocity cost."""
    from costmodel.core.resample import runs_at_resolution
    from costmodel.datasets.pioneer import import_pioneer

    paths = import_pioneer(shared_data("chavez2018"), tmp_path / "pioneer", pattern="custom1_training_[123].csv",
                           progress=False)
    runs = list(runs_at_resolution([costmodel.read_run(p) for p in paths], get_robot("pioneer3at").resolution))
    student = costmodel.transfer(residual_teacher, runs, robot="pioneer3at", cost="velocity", frozen=8, epochs=2,
                                 **FAST)
    check_student(student, residual_teacher, runs, "pioneer3at", "velocity", tmp_path)
    assert student.card["lineage"]["adapter"] is None                  # both see elevation alone


def test_a_thesis_network_teacher_gives_a_spot_residual_student(scarab_runs, spot_runs, tmp_path):
    teacher = costmodel.train(scarab_runs, robot="scarab2", cost="slope", epochs=2, seed=0, val_runs=[],
                              architecture_id=ARCHITECTURE_ID, **FAST)
    student = costmodel.transfer(teacher, spot_runs, robot="spot", cost="angle", frozen=0, epochs=2,
                                 architecture_id=RESIDUAL_ID, **FAST)
    check_student(student, teacher, spot_runs, "spot", "angle", tmp_path)
    # and a residual teacher gives a thesis-network student when asked
    plain = costmodel.transfer(student, scarab_runs, robot="scarab2", cost="velocity", frozen=0, epochs=1,
                               architecture_id=ARCHITECTURE_ID, **FAST)
    assert plain.card["architecture"]["id"] == ARCHITECTURE_ID and "linear" not in plain.card["lineage"]


def test_auto_weighs_residual_candidates_on_the_same_poses(residual_teacher, scarab_runs):
    student = costmodel.transfer(residual_teacher, scarab_runs, robot="scarab2", cost="velocity", frozen="auto",
                                 epochs=2, folds=1, **FAST)
    assert isinstance(student, ResidualModel)
    auto = student.card["lineage"]["auto"]
    assert set(auto["validation"]) == {"direct", "t0", "t4", "t8"}
    poses = {score["n"] for score in auto["validation"].values()}
    assert len(poses) == 1 and poses.pop() > 0                   # every candidate scored the same poses
    # the direct candidate is a residual model too, with the linear part of the same fit runs
    fit_runs, _, _ = student_split(scarab_runs, 0.2, 0)
    assert student.head == fit_linear_head(fit_runs, "velocity", get_robot("scarab2").footprint)


def test_cli_transfers_from_a_residual_teacher(residual_teacher, scarab_runs, tmp_path, capsys):
    teacher_dir = residual_teacher.save(tmp_path / "teacher")
    files = [write_run(tmp_path / f"run{k}.h5", run) for k, run in enumerate(scarab_runs)]
    out = tmp_path / "student"
    assert main(["transfer", "--teacher", str(teacher_dir), "--data", *map(str, files), "--robot", "scarab2",
                 "--cost", "slope", "--epochs", "1", "--frozen", "8", "--batch-size", "64", "--out", str(out)]) == 0
    assert "frozen 8" in capsys.readouterr().out
    card = json.loads((out / "card.json").read_text())
    assert card["architecture"]["id"] == RESIDUAL_ID and card["lineage"]["linear"]["cost_method"] == "slope"
    assert main(["transfer", "--teacher", str(teacher_dir), "--data", *map(str, files), "--robot", "scarab2",
                 "--cost", "slope", "--epochs", "1", "--frozen", "0", "--architecture", FOURIER_ID,
                 "--out", str(tmp_path / "no")]) == 1
    assert capsys.readouterr().err.strip().splitlines() == [
        f"terrex: error: teacher 'spot-angle' is {RESIDUAL_ID}: its network cannot become a {FOURIER_ID} student's "
        f"(transfer keeps the network: {ARCHITECTURE_ID} and {RESIDUAL_ID} students from either of them, "
        f"{FOURIER_ID} from {FOURIER_ID})"]


def test_pairs_that_are_not_built_are_clear_errors(residual_teacher, scarab_runs):
    heading = costmodel.train(scarab_runs[:1], robot="scarab2", cost="slope", epochs=1, val_runs=[],
                              architecture_id=FOURIER_ID, **FAST)
    with pytest.raises(TerrexError, match=f"is {FOURIER_ID}: its network cannot become a {RESIDUAL_ID}"):
        costmodel.transfer(heading, scarab_runs, robot="scarab2", cost="slope", frozen=0, architecture_id=RESIDUAL_ID)
    with pytest.raises(TerrexError, match="unknown architecture 'terrex-cnn-v9'"):
        costmodel.transfer(residual_teacher, scarab_runs, robot="scarab2", cost="slope", frozen=0,
                           architecture_id="terrex-cnn-v9")


def test_evaluate_scores_a_residual_model_with_its_linear_part(residual_teacher, spot_runs):
    """RMSE and MAPE over the poses ``score_cells`` scores at their cell and yaw (not its network's
    residual alone)."""
    run = spot_runs[2]
    rows, cols = run.pose_cells()
    predicted = residual_teacher.score_cells(run.map, rows, cols, run.trajectory.yaw)
    measured = run.cost("angle")
    keep = np.isfinite(predicted) & np.isfinite(measured) & (measured > 0)
    scores = costmodel.evaluate(residual_teacher, [run])
    assert scores["n"] == int(keep.sum()) > 0
    np.testing.assert_allclose(scores["rmse"], np.sqrt(np.mean((predicted[keep] - measured[keep]) ** 2)), rtol=1e-5)
