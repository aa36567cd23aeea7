"""Transfer: the name-aware adapter, frozen layers, lineage, the automatic choice, the CLI."""

from __future__ import annotations

import json

import numpy as np
import pytest
import torch

import costmodel
from app.cli.main import main
from costmodel.errors import TerrexError
from costmodel.features import feature_channels
from costmodel.h5files import write_run
from costmodel.sim import generate_terrain, simulate_run
from costmodel.transfer_learning import (DIRECT, Selection, Student, decide, make_student, prob_lower_rmse, student_network,
                                student_folds, train_variant, transfer)

ELEVATION = ("elevation",)
COLOUR = ("elevation", "a", "b")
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
    return sim_runs("scarab2", range(100, 112))


@pytest.fixture(scope="module")
def spot_teacher(one_thread):
    return costmodel.train(sim_runs("spot", range(200, 203)), robot="spot", cost="angle", epochs=3, seed=0,
                           val_runs=[], **FAST)


@pytest.fixture(scope="module")
def slope_teacher(scarab_runs):
    """A teacher that knows the student's task well: the same robot and cost, 8 runs, 40 epochs."""
    return costmodel.train(scarab_runs[:8], robot="scarab2", cost="slope", epochs=40, seed=0, val_runs=[], **FAST)


def state(network) -> dict[str, torch.Tensor]:
    return {name: tensor.detach().clone() for name, tensor in network.state_dict().items()}


def test_adapter_is_identity_on_shared_channel_names_and_zero_elsewhere(spot_teacher):
    student = feature_channels(COLOUR)              # dx, dy, dxy, a, b  →  teacher's dx, dy, dxy
    network = student_network(spot_teacher, student)
    weight = network.adapter.weight[:, :, 0, 0].detach().numpy()
    assert weight.shape == (3, 5)
    assert np.array_equal(weight, np.hstack([np.eye(3), np.zeros((3, 2))]))
    assert np.array_equal(network.adapter.bias.detach().numpy(), np.zeros(3))
    # the student starts as exactly the teacher on what they share, whatever its colour
    x = torch.randn(16, 5, 7, 7)
    network.eval()
    with torch.no_grad():
        assert torch.allclose(network(x), spot_teacher.network(x[:, :3]), rtol=1e-5)
    # same feature channels: no adapter, the teacher's weights as they are
    same = student_network(spot_teacher, feature_channels(ELEVATION))
    assert same.adapter is None
    assert all(torch.equal(a, b) for a, b in zip(state(same).values(), state(spot_teacher.network).values()))


def test_adapter_composes_with_the_teachers_own_adapter(spot_teacher, scarab_runs):
    colour_student = transfer(spot_teacher, scarab_runs[:2], robot="scarab2", cost="slope", frozen=4, epochs=2,
                              **FAST)
    # back to an elevation-only robot: the teacher's 5 → 3 adapter after a 3 → 5 name-aware map
    again = student_network(colour_student, feature_channels(ELEVATION))
    inner = colour_student.network.adapter
    expected = inner.weight[:, :3, 0, 0]
    assert torch.allclose(again.adapter.weight[:, :, 0, 0], expected)
    assert torch.allclose(again.adapter.bias, inner.bias)
    x = torch.randn(8, 3, 7, 7)
    padded = torch.cat([x, torch.zeros(8, 2, 7, 7)], dim=1)
    again.eval()
    with torch.no_grad():
        assert torch.allclose(again(x), colour_student.network(padded), rtol=1e-5)


@pytest.mark.parametrize("frozen", [4, 8])
def test_frozen_layers_and_their_batch_norm_statistics_do_not_change(slope_teacher, scarab_runs, frozen):
    before = state(slope_teacher.network)
    student = transfer(slope_teacher, scarab_runs[8:10], robot="scarab2", cost="difference", frozen=frozen,
                       epochs=3, **FAST)
    after = state(student.network)
    numbers = {name: number for number, name, _ in student.network.layer_list()}
    changed = set()
    for key, tensor in after.items():
        layer = key.split(".")[1]
        if not torch.equal(tensor, before[key]):
            changed.add(layer)
        if numbers[layer] <= frozen:
            assert torch.equal(tensor, before[key]), f"{key} of frozen layer {layer} changed"
    assert "dense1" in changed and "dense2" in changed
    assert ("conv2" in changed) == (frozen < 5) and ("bn2" in changed) == (frozen < 6)
    assert student.card["lineage"]["frozen_layers"] == frozen


def test_card_records_the_lineage_and_survives_saving(spot_teacher, scarab_runs, tmp_path):
    student = transfer(spot_teacher, scarab_runs[:3], robot="scarab2", cost="velocity", frozen=0, epochs=2, **FAST)
    lineage = student.card["lineage"]
    teacher_card = spot_teacher.card
    assert lineage["teacher"]["ref"] == f"{teacher_card['name']}@{teacher_card['version']}"
    assert lineage["teacher"]["weights_sha256"] == teacher_card["weights_sha256"]
    assert lineage["teacher"]["robot"] == "spot" and lineage["teacher"]["window"] == 16
    assert lineage["adapter"] == {"from": feature_channels(COLOUR), "to": feature_channels(ELEVATION)}
    assert lineage["frozen_layers"] == 0
    loaded = costmodel.load_model(student.save(tmp_path / "student"))
    assert loaded.card["lineage"] == lineage
    run = scarab_runs[5]
    assert costmodel.evaluate(loaded, [run]) == costmodel.evaluate(student, [run])


def test_window_is_the_students_teacher_16_to_student_8(spot_teacher, scarab_runs):
    student = transfer(spot_teacher, scarab_runs[:2], robot="scarab2", cost="slope", channels=list(ELEVATION),
                       frozen=4, epochs=2, **FAST)
    assert spot_teacher.window == 16 and student.window == 8
    assert student.card["lineage"]["adapter"] is None
    terrain = scarab_runs[6].map
    costs = student.costmap(terrain)
    rows, cols = np.nonzero(np.isfinite(costs))
    pick = np.random.default_rng(0).choice(rows.size, 200, replace=False)
    reference = student.score_cells(terrain, rows[pick], cols[pick])
    np.testing.assert_allclose(costs[rows[pick], cols[pick]], reference, rtol=1e-4)


def test_auto_keeps_a_transfer_that_helps(slope_teacher, scarab_runs):
    entries = []
    # three epochs leave the direct model near its constant start; the teacher already knows the terrain
    model = transfer(slope_teacher, scarab_runs[8:11], robot="scarab2", cost="slope", frozen="auto", epochs=3,
                     progress=entries.append, **FAST)
    auto = model.card["lineage"]["auto"]
    assert model.card["negative_transfer"] is False and auto["negative_transfer"] is False
    assert auto["choice"] in ("t0", "t4", "t8") and auto["prob_better"] >= 0.95
    assert model.card["lineage"]["frozen_layers"] == int(auto["choice"][1:])
    assert model.card["lineage"]["teacher"]["ref"] == "scarab2-slope@1"
    # cross-validated: every scorable pose of the three runs, each predicted by a model that never saw its run
    poses = costmodel.evaluate(model, scarab_runs[8:11])["n"]
    assert auto["validation_groups"] == 3 and auto["validation"]["direct"]["n"] == poses
    # one epoch count over all thirteen trainings (3 folds x 4 variants, then the final one), each stage named
    assert [e["epoch"] for e in entries] == list(range(1, 40)) and entries[-1]["epochs"] == 39
    assert entries[0]["stage"] == "select0:direct" and entries[-1]["stage"] == "final"


def test_auto_returns_direct_and_says_negative_transfer_for_a_useless_teacher(scarab_runs):
    """A teacher trained to reproduce noise (costs unrelated to the terrain) on other runs."""
    noise_runs = sim_runs("scarab2", range(300, 303))
    for k, run in enumerate(noise_runs):
        rng = np.random.default_rng(k)
        run.costs["velocity"] = 1.0 + 9.0 * rng.random(len(run.trajectory))
    useless = costmodel.train(noise_runs, robot="scarab2", cost="velocity", epochs=40, seed=0, val_runs=[], **FAST)
    model = transfer(useless, scarab_runs[7:10], robot="scarab2", cost="slope", frozen="auto", epochs=25, **FAST)
    card = model.card
    assert card["negative_transfer"] is True and card["lineage"]["auto"]["choice"] == DIRECT
    assert card["lineage"]["teacher"] is None and card["lineage"]["rejected_teacher"]["ref"] == useless.card["name"] + "@1"
    direct = costmodel.train(scarab_runs[7:10], robot="scarab2", cost="slope", epochs=25, seed=0, val_runs=[],
                             **{**Student.train_options(make_student(None, scarab_runs[7:10], robot="scarab2",
                                                                     cost="slope", channels=None, epochs=25, seed=0,
                                                                     options=dict(FAST)))})
    assert all(torch.equal(a, b) for a, b in zip(state(model.network).values(), state(direct.network).values()))


def test_auto_equals_the_chosen_variant_retrained_on_all_runs(slope_teacher, scarab_runs):
    runs = scarab_runs[8:10]
    model = transfer(slope_teacher, runs, robot="scarab2", cost="difference", frozen="auto", epochs=3, **FAST)
    student = make_student(slope_teacher, runs, robot="scarab2", cost="difference", channels=None, epochs=3, seed=0,
                           options=dict(FAST))
    again = train_variant(slope_teacher, student, model.card["lineage"]["auto"]["choice"], runs, [], None, "x")
    assert all(torch.equal(a, b) for a, b in zip(state(model.network).values(), state(again.network).values()))


def test_cross_validation_folds_validate_every_run_once(scarab_runs):
    runs = scarab_runs[:5]
    student = make_student(None, runs, robot="scarab2", cost="slope", channels=None, epochs=1, seed=0, options={})
    folds, how = student_folds(student, runs)
    assert len(folds) == 3 and "3-fold by run" in how
    validated = [run.source for _, val in folds for run in val]
    assert sorted(validated) == sorted(run.source for run in runs)
    for fit, val in folds:
        assert not {r.source for r in fit} & {r.source for r in val} and len(fit) + len(val) == 5
    # two runs: two folds, one run each
    assert [len(val) for _, val in student_folds(student, runs[:2])[0]] == [1, 1]


def test_one_student_run_is_cut_into_contiguous_time_chunks(scarab_runs):
    run = scarab_runs[0]
    student = make_student(None, [run], robot="scarab2", cost="slope", channels=None, epochs=1, seed=0, options={})
    folds, how = student_folds(student, [run])
    assert len(folds) == 3 and "time chunks" in how
    chunks = [val[0] for _, val in folds]
    assert np.array_equal(np.concatenate([c.trajectory.t for c in chunks]), run.trajectory.t)
    assert all(chunk.map is run.map for chunk in chunks)
    fit, val = folds[1]
    assert [c.source for c in fit] == [chunks[0].source, chunks[2].source]


def test_decision_rule_needs_confidence_not_just_a_lower_rmse():
    rng = np.random.default_rng(0)
    measured = 1.0 + rng.random(400)
    groups, blocks = np.arange(400) // 100, np.arange(400) // 20      # 4 validation runs of 5 blocks
    noise = rng.normal(0, 1.0, 400)
    clearly = {"direct": measured + noise, "t4": measured + 0.5 * noise, "t0": measured + noise * 1.2}
    assert decide(clearly, measured, groups, blocks, confidence=0.95, resamples=500, seed=0)[:2] == ("t4", "t4")
    # a lower RMSE over all runs, made of runs where it is better and one where it is worse
    scale = np.where(groups == 3, 1.25, 0.85)
    mixed = {"direct": measured + noise, "t4": measured + scale * noise}
    assert np.sqrt(np.mean((mixed["t4"] - measured) ** 2)) < np.sqrt(np.mean(noise ** 2))
    choice, best, prob = decide(mixed, measured, groups, blocks, confidence=0.95, resamples=500, seed=0)
    assert best == "t4" and choice == DIRECT and 0.5 < prob < 0.95
    # the same gap inside one run only (no other run to disagree) is confident: runs are the evidence
    one_run = np.zeros(400, dtype=np.int64)
    assert prob_lower_rmse(mixed["t4"] - measured, noise, one_run, blocks, resamples=500, seed=0) > prob
    assert prob_lower_rmse(noise * 0.5, noise, groups, blocks, resamples=200, seed=1) == 1.0


def test_bad_transfer_requests_are_clear_errors(spot_teacher, scarab_runs):
    with pytest.raises(TerrexError, match="frozen must be 'auto' or a number"):
        transfer(spot_teacher, scarab_runs[:2], robot="scarab2", cost="slope", frozen=20)
    with pytest.raises(TerrexError, match="unknown transfer option"):
        transfer(spot_teacher, scarab_runs[:2], robot="scarab2", cost="slope", frozen=0, colour=True)
    with pytest.raises(TerrexError, match="is a 'scarab2' run"):
        transfer(spot_teacher, scarab_runs[:2], robot="spot", cost="angle", frozen=0)
    with pytest.raises(TerrexError, match="no map layer"):
        transfer(spot_teacher, scarab_runs[:2], robot="scarab2", cost="slope", channels=["elevation", "ir"], frozen=0)
    with pytest.raises(TerrexError, match="at least one student run"):
        transfer(spot_teacher, [], robot="scarab2", cost="slope")


def test_cli_transfer_writes_the_student_and_prints_the_choice(spot_teacher, scarab_runs, tmp_path, capsys):
    teacher_dir = spot_teacher.save(tmp_path / "teacher")
    files = [write_run(tmp_path / f"run{k}.h5", run) for k, run in enumerate(scarab_runs[:3])]
    out = tmp_path / "student"
    args = ["transfer", "--teacher", str(teacher_dir), "--data", *map(str, files), "--robot", "scarab2",
            "--cost", "slope", "--epochs", "2", "--out", str(out)]
    assert main(args + ["--frozen", "4"]) == 0
    printed = capsys.readouterr().out
    assert "frozen 4" in printed and str(out) in printed
    card = json.loads((out / "card.json").read_text())
    assert card["lineage"]["frozen_layers"] == 4 and card["window"] == 8
    assert (out / "learning_curve.png").stat().st_size > 0
    assert main(args + ["--frozen", "auto", "--json"]) == 0
    summary = json.loads(capsys.readouterr().out.strip().splitlines()[-1])
    assert summary["choice"] in ("direct", "t0", "t4", "t8")
    assert summary["negative_transfer"] == (summary["choice"] == "direct")
    assert main(args[:2] + [str(tmp_path / "nowhere")] + args[3:] + ["--frozen", "0"]) == 1
    assert "terrex: error:" in capsys.readouterr().err
    with pytest.raises(SystemExit):          # argparse: --frozen takes 0, 4, 8 or auto
        main(args + ["--frozen", "3"])


def test_selection_record_is_json(scarab_runs):
    selection = Selection(choice=DIRECT, best_transfer="t4", prob_better=0.5, confidence=0.95,
                          scores={"direct": {"rmse": 1.0, "mape": 10.0, "n": 3}}, split="by run", validation_groups=2,
                          validation_blocks=3)
    assert json.loads(json.dumps(selection.record()))["negative_transfer"] is True
    assert "negative transfer" in selection.summary()
