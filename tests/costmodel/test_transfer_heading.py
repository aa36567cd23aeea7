"""Transfer with a heading-aware (``terrex-fourier-v1``) teacher: the student and the direct
model are heading-aware too, on the student's footprint window widened by the teacher's reach,
between robots of other windows and channels (a name-aware adapter), with frozen layers kept,
the automatic choice, the CLI; and the mixes that are not built are clear errors."""

from __future__ import annotations

import json

import numpy as np
import pytest
import torch

import costmodel
from app.cli.main import main
from costmodel.core.errors import TerrexError
from costmodel.io.h5files import write_run
from costmodel.learn.ensembles import train_ensemble
from costmodel.model.features import feature_channels
from costmodel.model.fourier import FOURIER_ID
from costmodel.model.heading_model import HeadingModel
from costmodel.model.network import ARCHITECTURE_ID
from costmodel.sim import generate_terrain, simulate_run

FAST = {"batch_size": 64, "average_cells": True}


def sim_runs(robot: str, seeds: range, duration_s: float = 30.0) -> list:
    return [simulate_run(generate_terrain(seed, size_m=8.0), robot, seed, duration_s=duration_s) for seed in seeds]


@pytest.fixture(autouse=True, scope="module")
def one_thread():
    """Small networks: one thread is as fast and never oversubscribes a busy machine."""
    threads = torch.get_num_threads()
    torch.set_num_threads(1)
    yield
    torch.set_num_threads(threads)


@pytest.fixture(scope="module")
def scarab_runs(one_thread) -> list:
    return sim_runs("scarab2", range(100, 106))


@pytest.fixture(scope="module")
def teacher(scarab_runs) -> HeadingModel:
    """A heading-aware scarab2 teacher (window 8 + 2 × 3 cells, colour channels)."""
    return costmodel.train(scarab_runs[:3], robot="scarab2", cost="slope", epochs=3, seed=0, val_runs=[],
                           architecture_id=FOURIER_ID, **FAST)


def state(network) -> dict[str, torch.Tensor]:
    return {name: tensor.detach().clone() for name, tensor in network.state_dict().items()}


@pytest.fixture(scope="module")
def spot_runs(one_thread) -> list:
    return sim_runs("spot", range(300, 302), duration_s=20.0)


@pytest.fixture(scope="module")
def spot_teacher(spot_runs) -> HeadingModel:
    """A heading-aware spot teacher (window 16 + 2 × 3 cells, elevation only)."""
    return costmodel.train(spot_runs[:1], robot="spot", cost="angle", epochs=1, seed=0, val_runs=[],
                           architecture_id=FOURIER_ID, **FAST)


@pytest.mark.slow  # transfers between two robots, each way (a few seconds)
@pytest.mark.parametrize("direction", ["scarab2 to spot", "spot to scarab2"])
def test_a_heading_teacher_transfers_to_another_robot(request, direction, tmp_path):
    source, robot = direction.split(" to ")
    teacher = request.getfixturevalue("teacher" if source == "scarab2" else "spot_teacher")
    runs = request.getfixturevalue("spot_runs" if robot == "spot" else "scarab_runs")[-2:]
    cost, footprint = ("angle", 16) if robot == "spot" else ("slope", 8)
    before = state(teacher.network)
    student = costmodel.transfer(teacher, runs, robot=robot, cost=cost, frozen=4, epochs=2, **FAST)
    assert isinstance(student, HeadingModel) and student.card["architecture"]["id"] == FOURIER_ID
    reach = teacher.card["architecture"]["layers"]["reach"]
    assert student.card["architecture"]["layers"]["harmonics"] == teacher.harmonics
    assert student.window == footprint + 2 * reach                 # the student's footprint, the teacher's reach
    lineage = student.card["lineage"]
    channels = {"spot": ["elevation"], "scarab2": ["elevation", "a", "b"]}
    assert lineage["adapter"] == {"from": feature_channels(channels[robot]), "to": feature_channels(channels[source])}
    after = state(student.network)
    numbers = {name: number for number, name, _ in student.network.layer_list()}
    for key, tensor in after.items():
        if key.startswith("body.") and numbers[key.split(".")[1]] <= 4:
            assert torch.equal(tensor, before[key]), f"{key} of a frozen layer changed"
    assert not torch.equal(after["body.dense2.weight"], before["body.dense2.weight"])
    # the student scores every heading from one pass, and its artifact loads as what it is
    loaded = costmodel.load_model(student.save(tmp_path / "student"))
    assert isinstance(loaded, HeadingModel) and loaded.card["lineage"] == lineage
    terrain = runs[0].map
    every = loaded.costmap(terrain, heading="all", headings=8)
    rows, cols = np.nonzero(np.isfinite(every[0]))
    pick = np.random.default_rng(0).choice(rows.size, 100, replace=False)
    np.testing.assert_allclose(every[3, rows[pick], cols[pick]],
                               loaded.score_cells(terrain, rows[pick], cols[pick], 2 * np.pi * 3 / 8), rtol=1e-4)


@pytest.mark.slow  # four candidates on one fold (a few seconds)
def test_auto_weighs_heading_aware_candidates_of_the_teachers_design(teacher, scarab_runs):
    student = costmodel.transfer(teacher, scarab_runs[3:6], robot="scarab2", cost="slope", frozen="auto", epochs=2,
                                 folds=1, **FAST)
    assert isinstance(student, HeadingModel)
    auto = student.card["lineage"]["auto"]
    assert set(auto["validation"]) == {"direct", "t0", "t4", "t8"}
    assert student.card["architecture"]["layers"]["reach"] == teacher.card["architecture"]["layers"]["reach"]
    assert student.window == teacher.window


@pytest.mark.slow  # a transfer through the CLI (a few seconds)
def test_cli_transfers_from_a_heading_teacher(teacher, scarab_runs, tmp_path, capsys):
    teacher_dir = teacher.save(tmp_path / "teacher")
    files = [write_run(tmp_path / f"run{k}.h5", run) for k, run in enumerate(scarab_runs[3:5])]
    out = tmp_path / "student"
    assert main(["transfer", "--teacher", str(teacher_dir), "--data", *map(str, files), "--robot", "scarab2",
                 "--cost", "velocity", "--epochs", "1", "--frozen", "8", "--out", str(out)]) == 0
    assert "frozen 8" in capsys.readouterr().out
    card = json.loads((out / "card.json").read_text())
    assert card["architecture"]["id"] == FOURIER_ID and card["lineage"]["frozen_layers"] == 8


def test_mixes_that_are_not_built_are_clear_errors(teacher, scarab_runs):
    with pytest.raises(TerrexError, match="at least 12 cells"):
        costmodel.transfer(teacher, scarab_runs[3:5], robot="scarab2", cost="slope", frozen=0, window=10)
    ensemble = train_ensemble(scarab_runs[:2], members=2, workers=1, robot="scarab2", cost="slope", epochs=1,
                              architecture_id=ARCHITECTURE_ID, val_fraction=0.5, **FAST)
    with pytest.raises(TerrexError, match="is an ensemble of 2"):
        costmodel.transfer(ensemble, scarab_runs[3:5], robot="scarab2", cost="slope", frozen=0)
