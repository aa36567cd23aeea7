"""Transfer: the name-aware adapter, frozen layers, lineage, the automatic choice, the CLI; and
from a heading-aware teacher (terrex-fourier-v1) between robots, its clear errors."""

from __future__ import annotations

import json

import numpy as np
import pytest
import torch

import costmodel
from app.cli.main import main
from costmodel.core.errors import TerrexError
from costmodel.learn.ensembles import train_ensemble
from costmodel.model.features import feature_channels
from costmodel.model.fourier import FOURIER_ID
from costmodel.model.heading_model import HeadingModel
from costmodel.model.network import ARCHITECTURE_ID
from costmodel.io.h5files import write_run
from costmodel.sim import generate_terrain, simulate_run
from costmodel.learn.transfer import (DIRECT, Selection, decide, fold_splits, make_student, prob_lower_rmse,
                                         student_network, student_split, train_variant, transfer)
from costmodel.learn.transfer.selection import MARGIN, decide_folds

ELEVATION = ("elevation",)
COLOUR = ("elevation", "a", "b")
FAST = {"batch_size": 64, "average_cells": True}
# teachers of the thesis network (scarab2's default for velocity and slope is heading-aware:
# transfer from a heading-aware teacher is tested at the end of this module)
THESIS = {"architecture_id": ARCHITECTURE_ID}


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
                           val_runs=[], architecture_id="terrex-cnn-v1", **FAST)   # (spot's default: residual)


@pytest.fixture(scope="module")
def slope_teacher(scarab_runs):
    """A teacher that knows the student's task well: the same robot and cost, 8 runs, 40 epochs."""
    return costmodel.train(scarab_runs[:8], robot="scarab2", cost="slope", epochs=40, seed=0, val_runs=[], **FAST, **THESIS)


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
    assert auto["validation"][auto["choice"]]["rmse"] < 0.9 * auto["validation"]["direct"]["rmse"]
    assert model.card["lineage"]["frozen_layers"] == int(auto["choice"][1:])
    assert model.card["lineage"]["teacher"]["ref"] == "scarab2-slope@1"
    # three folds, each holding out one of the three terrains: every run validated once, by
    # candidates trained on the two others, as much data as the returned model (fold 0's)
    splits = fold_splits(scarab_runs[8:11], 0.2, 0, 3)
    assert len(splits) == 3 and auto["folds"] == 3 and auto["validation_groups"] == 3
    assert sorted(v[0].source for _, v, _ in splits) == sorted(r.source for r in scarab_runs[8:11])
    assert splits[0][:2] == student_split(scarab_runs[8:11], 0.2, 0)[:2]
    assert auto["validation"]["direct"]["n"] == costmodel.evaluate(model, scarab_runs[8:11])["n"]
    fit_runs = splits[0][0]
    assert {d["source"] for d in model.card["datasets"] if d["role"] == "train"} == {r.source for r in fit_runs}
    # one epoch count over the eight trainings: the four candidates on fold 0, then direct and
    # fold 0's best transfer (it passed the screen) on folds 1 and 2, each stage named
    assert auto["screened_out"] is False and auto["best_transfer"] == auto["choice"]
    assert [e["epoch"] for e in entries] == list(range(1, 25)) and entries[-1]["epochs"] == 24
    assert [e["stage"] for e in entries[::3]] == ["fold0:direct", "fold0:t0", "fold0:t4", "fold0:t8", "fold1:direct",
                                                  f"fold1:{auto['choice']}", "fold2:direct", f"fold2:{auto['choice']}"]
    assert set(auto["validation"]) == {"direct", auto["choice"]} and set(auto["fold0"]) == {"direct", "t0", "t4", "t8"}


def test_auto_returns_direct_and_says_negative_transfer_for_a_useless_teacher(scarab_runs):
    """A teacher that has learned nothing: every weight zero, one number everywhere. (A teacher
    fitted to noise is not useless here: its random features, retrained, beat a direct model
    of 25 epochs on held-out terrain — measured — and auto rightly keeps such a transfer.)"""
    useless = costmodel.train(sim_runs("scarab2", range(300, 302)), robot="scarab2", cost="velocity", epochs=2,
                              seed=0, val_runs=[], **FAST, **THESIS)
    with torch.no_grad():
        for parameter in useless.network.parameters():
            parameter.zero_()
    runs = scarab_runs[7:10]
    entries = []
    model = transfer(useless, runs, robot="scarab2", cost="slope", frozen="auto", epochs=25, progress=entries.append,
                     **FAST)
    card = model.card
    assert card["negative_transfer"] is True and card["lineage"]["auto"]["choice"] == DIRECT
    # fold 0's screen stops it: no transfer is 10 % better there, so no further fold is trained
    assert card["lineage"]["auto"]["screened_out"] is True and card["lineage"]["auto"]["folds"] == 1
    assert {e["stage"].split(":")[0] for e in entries} == {"fold0"}
    assert card["lineage"]["teacher"] is None and card["lineage"]["rejected_teacher"]["ref"] == useless.card["name"] + "@1"
    # exactly the direct model of the same recipe on the same split, its fall-back toward the constant included
    fit_runs, val_runs, _ = student_split(runs, 0.2, 0)
    student = make_student(None, runs, robot="scarab2", cost="slope", channels=None, epochs=25, seed=0,
                           options=dict(FAST))
    direct = costmodel.train(fit_runs, robot="scarab2", cost="slope", epochs=25, seed=0, val_runs=val_runs,
                             window_frame="map", **student.train_options(), **THESIS)
    assert direct.card["training"]["fallback"]["rule"] == "shrink"
    assert all(torch.equal(a, b) for a, b in zip(state(model.network).values(), state(direct.network).values()))


def test_auto_returns_the_chosen_candidate_as_trained(slope_teacher, scarab_runs):
    runs = scarab_runs[8:10]
    model = transfer(slope_teacher, runs, robot="scarab2", cost="difference", frozen="auto", epochs=3, **FAST)
    student = make_student(slope_teacher, runs, robot="scarab2", cost="difference", channels=None, epochs=3, seed=0,
                           options=dict(FAST))
    fit_runs, val_runs, _ = student_split(runs, 0.2, 0)
    again = train_variant(slope_teacher, student, model.card["lineage"]["auto"]["choice"], fit_runs, val_runs, None, "x")
    assert all(torch.equal(a, b) for a, b in zip(state(model.network).values(), state(again.network).values()))


def test_transfers_train_with_the_generalizing_recipe(slope_teacher, scarab_runs):
    model = transfer(slope_teacher, scarab_runs[8:11], robot="scarab2", cost="velocity", frozen=4, epochs=60,
                     patience=3, **FAST)
    training = model.card["training"]
    assert training["loss"] == "mse" and training["weight_decay"] == 1e-4 and training["augmentation"] == "dihedral"
    assert training["epochs_run"] < 60 and training["best_epoch"] == training["epochs_run"] - 3   # stopped early
    # the recipe's fall-back for scarab2 velocity (recipe.DEFAULT_FALLBACKS): the network or the constant
    assert training["fallback"]["rule"] == "constant" and training["fallback"]["alpha"] in (0.0, 1.0)
    assert training["samples"]["val"] > 0


def test_the_split_holds_out_terrain_or_the_end_of_a_single_run(scarab_runs):
    runs = scarab_runs[:5]
    fit_runs, val_runs, how = student_split(runs, 0.2, 0)
    assert len(val_runs) == 1 and len(fit_runs) == 4 and "terrains" in how
    assert not {r.source for r in fit_runs} & {r.source for r in val_runs}
    run = scarab_runs[0]
    fit_runs, val_runs, how = student_split([run], 0.2, 0)
    assert len(fit_runs) == 4 and len(val_runs) == 1 and "the one run" in how
    pieces = fit_runs + val_runs
    assert np.array_equal(np.concatenate([p.trajectory.t for p in pieces]), run.trajectory.t)
    assert all(p.map is run.map for p in pieces)
    assert student_split([run], 0.0, 0)[1] == []
    # the other folds of one run: the chunks before its last, each held out in turn
    folds = fold_splits([run], 0.2, 0, 3)
    assert [len(v[0].trajectory) for _, v, _ in folds] == [len(p.trajectory) for p in pieces[::-1][:3]]
    assert all(len(fit) == 4 for fit, _, _ in folds)
    # five runs: one held-out terrain per fold, never the same twice
    held = [v[0].source for _, v, _ in fold_splits(scarab_runs[:5], 0.2, 0, 3)]
    assert len(set(held)) == 3
    with pytest.raises(TerrexError, match="val_fraction must be above 0"):
        transfer(costmodel.train([run], robot="scarab2", cost="slope", epochs=1, val_runs=[], **FAST, **THESIS), [run],
                 robot="scarab2", cost="slope", frozen="auto", epochs=1, val_fraction=0.0, **FAST)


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
    # too few validation blocks decide nothing: direct, however clear the gap
    assert decide(clearly, measured, groups, blocks, confidence=0.95, resamples=500, seed=0, min_blocks=21)[0] == DIRECT
    # the two steps: fold 0 screens (a 5 % gain there stops it, whatever the other folds say),
    # then its best transfer must hold the margin over all folds pooled
    def fold(predictions, rows):
        return ({name: values[rows] for name, values in predictions.items()}, measured[rows], groups[rows] % 2,
                blocks[rows] - blocks[rows].min())
    first, second = np.arange(200), np.arange(200, 400)
    small_then_large = {"direct": measured + noise, "t4": measured + np.where(groups < 2, 0.95, 0.3) * noise,
                        "t0": measured + noise * 1.2}
    choice, best, _, screened = decide_folds([fold(small_then_large, first), fold(small_then_large, second)],
                                             confidence=0.95, resamples=500, seed=0)
    assert (choice, best, screened) == (DIRECT, "t4", True)
    large_then_worse = {"direct": measured + noise, "t4": measured + np.where(groups < 2, 0.5, 1.6) * noise}
    choice, best, _, screened = decide_folds([fold(large_then_worse, first), fold(large_then_worse, second)],
                                             confidence=0.95, resamples=500, seed=0)
    assert (choice, best, screened) == (DIRECT, "t4", False)
    choice, _, prob, screened = decide_folds([fold(clearly, first), fold(clearly, second)], confidence=0.95,
                                             resamples=500, seed=0)
    assert (choice, screened) == ("t4", False) and prob >= 0.95
    # a sure but small gain (5 % in every run) is not enough: the margin asks for 10 %
    small = {"direct": measured + noise, "t4": measured + 0.95 * noise}
    choice, best, prob = decide(small, measured, groups, blocks, confidence=0.95, resamples=500, seed=0, margin=MARGIN)
    assert MARGIN == 0.10 and best == "t4" and prob == 1.0 and choice == DIRECT
    assert decide(small, measured, groups, blocks, confidence=0.95, resamples=500, seed=0, margin=0.0)[0] == "t4"
    assert decide(clearly, measured, groups, blocks, confidence=0.95, resamples=500, seed=0, margin=MARGIN)[0] == "t4"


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
    # the candidates trained in two worker processes (the default) or in this one: the same model
    # (and without --json, the one line says the choice and why, as the card's record has it)
    weights = (out / "model.safetensors").read_bytes()
    assert main(args + ["--frozen", "auto", "--workers", "1"]) == 0
    assert (out / "model.safetensors").read_bytes() == weights
    auto = json.loads((out / "card.json").read_text())["lineage"]["auto"]
    assert auto["choice"] == summary["choice"]
    line = next(text for text in capsys.readouterr().out.splitlines() if text.startswith(("chose", "negative")))
    why = "no further fold trained" if auto["screened_out"] else f"over {auto['validation_groups']} held-out runs"
    assert why in line and f"{auto['folds']} folds" in line
    assert main(args[:2] + [str(tmp_path / "nowhere")] + args[3:] + ["--frozen", "0"]) == 1
    assert "terrex: error:" in capsys.readouterr().err
    with pytest.raises(SystemExit):          # argparse: --frozen takes 0, 4, 8 or auto
        main(args + ["--frozen", "3"])


def test_selection_record_is_json():
    selection = Selection(choice=DIRECT, best_transfer="t4", prob_better=0.5, confidence=0.95,
                          scores={"direct": {"rmse": 1.0, "mape": 10.0, "n": 3}}, split="by run", validation_groups=2,
                          validation_blocks=3, min_blocks=8)
    assert json.loads(json.dumps(selection.record()))["negative_transfer"] is True
    assert "negative transfer" in selection.summary() and "fewer than 8" in selection.summary()


# --- a heading-aware teacher (terrex-fourier-v1): the student and the direct model are heading-aware
# too, on the student's footprint window widened by the teacher's reach (docs/transfer.md)

@pytest.fixture(scope="module")
def heading_teacher(scarab_runs) -> HeadingModel:
    """A heading-aware scarab2 teacher (window 8 + 2 × 3 cells, colour channels)."""
    return costmodel.train(scarab_runs[:3], robot="scarab2", cost="slope", epochs=3, seed=0, val_runs=[],
                           architecture_id=FOURIER_ID, **FAST)


@pytest.fixture(scope="module")
def spot_runs(one_thread) -> list:
    return sim_runs("spot", range(300, 302), duration_s=20.0)


@pytest.fixture(scope="module")
def heading_spot_teacher(spot_runs) -> HeadingModel:
    """A heading-aware spot teacher (window 16 + 2 × 3 cells, elevation only)."""
    return costmodel.train(spot_runs[:1], robot="spot", cost="angle", epochs=1, seed=0, val_runs=[],
                           architecture_id=FOURIER_ID, **FAST)


@pytest.mark.slow  # transfers between two robots, each way (a few seconds)
@pytest.mark.parametrize("direction", ["scarab2 to spot", "spot to scarab2"])
def test_a_heading_teacher_transfers_to_another_robot(request, direction, tmp_path):
    source, robot = direction.split(" to ")
    teacher = request.getfixturevalue("heading_teacher" if source == "scarab2" else "heading_spot_teacher")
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
def test_auto_weighs_heading_aware_candidates_of_the_teachers_design(heading_teacher, scarab_runs):
    student = costmodel.transfer(heading_teacher, scarab_runs[3:6], robot="scarab2", cost="slope", frozen="auto", epochs=2,
                                 folds=1, **FAST)
    assert isinstance(student, HeadingModel)
    auto = student.card["lineage"]["auto"]
    assert set(auto["validation"]) == {"direct", "t0", "t4", "t8"}
    assert student.card["architecture"]["layers"]["reach"] == heading_teacher.card["architecture"]["layers"]["reach"]
    assert student.window == heading_teacher.window


@pytest.mark.slow  # a transfer through the CLI (a few seconds)
def test_cli_transfers_from_a_heading_teacher(heading_teacher, scarab_runs, tmp_path, capsys):
    teacher_dir = heading_teacher.save(tmp_path / "teacher")
    files = [write_run(tmp_path / f"run{k}.h5", run) for k, run in enumerate(scarab_runs[3:5])]
    out = tmp_path / "student"
    assert main(["transfer", "--teacher", str(teacher_dir), "--data", *map(str, files), "--robot", "scarab2",
                 "--cost", "velocity", "--epochs", "1", "--frozen", "8", "--out", str(out)]) == 0
    assert "frozen 8" in capsys.readouterr().out
    card = json.loads((out / "card.json").read_text())
    assert card["architecture"]["id"] == FOURIER_ID and card["lineage"]["frozen_layers"] == 8


def test_mixes_that_are_not_built_are_clear_errors(heading_teacher, scarab_runs):
    with pytest.raises(TerrexError, match="at least 12 cells"):
        costmodel.transfer(heading_teacher, scarab_runs[3:5], robot="scarab2", cost="slope", frozen=0, window=10)
    ensemble = train_ensemble(scarab_runs[:2], members=2, workers=1, robot="scarab2", cost="slope", epochs=1,
                              architecture_id=ARCHITECTURE_ID, val_fraction=0.5, **FAST)
    with pytest.raises(TerrexError, match="is an ensemble of 2"):
        costmodel.transfer(ensemble, scarab_runs[3:5], robot="scarab2", cost="slope", frozen=0)
