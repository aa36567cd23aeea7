"""The generalization protocol: terrain folds, scores, the linear geometric baseline, and the
smoke protocol end to end (nested choice, JSON line, table, figures, cache)."""

from __future__ import annotations

import json

import numpy as np
import pytest
from tests.testkit.data import shared_data

from app.cli.main import main
from costmodel.core.errors import FormatError
from costmodel.core.traversability import TRAVERSABLE
from costmodel.experiments.generalization import (FULL, QUICK, SCARAB_CANDIDATES, SMOKE, Candidate, Dataset, Fold,
                                                  choose, terrain_folds)
from costmodel.experiments.pools import pioneer_files
from costmodel.experiments.tasks import PREDICTIONS_FILE, model_dir
from costmodel.experiments.generalization_classify import PREDICTORS as LABEL_PREDICTORS
from costmodel.experiments.generalization_classify import Baselines
from costmodel.learn.metrics import ece
from costmodel.experiments.geometric import FEATURES, LinearGeometric, pose_features
from costmodel.experiments.scores import auc, coverage, predictor_scores, spearman
from costmodel.core.run import Run, Trajectory
from costmodel.core.terrain_map import TerrainMap


def test_terrain_folds_hold_out_whole_terrains_once():
    terrains = ["b", "a", "c", "a", "d", "e", "b"]
    assert terrain_folds(terrains, None, seed=0) == [["a"], ["b"], ["c"], ["d"], ["e"]]
    folds = terrain_folds(terrains, 2, seed=3)
    assert sorted(t for fold in folds for t in fold) == ["a", "b", "c", "d", "e"] and len(folds) == 2
    assert folds == terrain_folds(terrains, 2, seed=3) and {len(f) for f in folds} == {2, 3}


def test_every_robot_has_the_heading_aware_candidate():
    assert SCARAB_CANDIDATES[-1].options["architecture_id"] == "terrex-fourier-v1"
    assert any(c.options.get("architecture_id") == "terrex-fourier-v1" for d in QUICK.datasets for c in d.candidates)


def test_every_robots_default_architecture_is_a_candidate_of_its_cost_and_regressors_only_of_costs():
    from costmodel.learn.recipe import DEFAULT_ARCHITECTURES

    for dataset in FULL.datasets:
        for cost in dataset.costs:
            named = {c.options.get("architecture_id", "terrex-cnn-v1") for c in dataset.candidates_for(cost)}
            if cost != TRAVERSABLE:
                assert DEFAULT_ARCHITECTURES.get((dataset.robot, cost), "terrex-cnn-v1") in named
            else:
                assert "terrex-residual-v1" not in named      # a cost regressor, not a classifier
    spot = next(d for d in FULL.datasets if d.name == "spot")
    assert [c.name for c in spot.candidates_for("angle")] == ["map", "robot", "fourier", "residual"]


def test_the_inner_choice_scores_every_candidate_on_the_same_poses(tmp_path):
    # "wide" scores only the inner poses (its window leaves the border out) and is better there;
    # "narrow" is perfect on the border poses only "narrow" scores: judged on all of its own
    # poses it would win, on the poses both score it loses
    measured = np.array([1.0, 2.0, 3.0, 4.0, 5.0, 6.0])
    costs = {"narrow": measured + [0, 0.13, 0.13, 0.13, 0.13, 0],      # on its own poses: RMSE 0.106
             "wide": np.array([np.nan, 2.12, 3.12, 4.12, 5.12, np.nan])}
    dataset = Dataset("d", "scarab2", ("velocity",), None, None, candidates=(Candidate("narrow"), Candidate("wide")))
    fold = Fold(dataset, "velocity", 0, ["t0"], [], [], inner_validation=[["pool/run_a.h5"]])
    for name, cost in costs.items():
        model_dir(tmp_path, name).mkdir(parents=True)
        np.savez(model_dir(tmp_path, name) / PREDICTIONS_FILE, run_a=cost)
        fold.inner[name] = [name]
    choose(fold, tmp_path, {"pool/run_a.h5": measured})
    assert fold.chosen == "wide"
    assert fold.inner_rmse == pytest.approx({"narrow": 0.13, "wide": 0.12})


@pytest.mark.slow  # two heading-aware models' costmaps over every held-out fold (about 1.4 s of CPU)
def test_held_out_costmaps_of_a_heading_aware_fold_model(tmp_path):
    from tests.testkit.heading import random_heading_model, random_map

    from costmodel.experiments.generalization_figures import held_out_costmaps

    for seed in (0, 1):
        random_heading_model(seed=seed, headings=8).save(model_dir(tmp_path, f"m{seed}"))
    n = 20
    zeros = np.zeros(n)
    trajectory = Trajectory(np.arange(n) / 10, np.linspace(-1.0, 0.5, n), np.full(n, 3.0), zeros, zeros, zeros, zeros,
                            np.full(n, 0.15))
    run = Run("scarab2", "rough", "test", random_map((48, 56)), trajectory, {"velocity": np.full(n, 2.0)})
    dataset = Dataset("scarab2", "scarab2", ("velocity",), None, None, candidates=SCARAB_CANDIDATES)
    fold = Fold(dataset, "velocity", 0, ["t0"], [], ["run.h5"], members=["m0", "m1"])
    path = held_out_costmaps(tmp_path / "costmaps.png", {"scarab2": {"velocity": {"folds": [fold]}}},
                             {tmp_path / "run.h5": run}, tmp_path)
    assert path.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


def test_auc_spearman_and_coverage():
    label = np.array([1, 1, 0, 0, np.nan])
    assert auc(np.array([3.0, 2.0, 1.0, 0.0, 9.0]), label) == 1.0
    assert auc(np.array([0.0, 1.0, 2.0, 3.0, 9.0]), label) == 0.0
    assert auc(np.ones(5), label) == 0.5                     # ties count one half: a constant is chance
    assert auc(np.ones(3), np.array([1.0, 1.0, 1.0])) is None
    assert spearman(np.array([1.0, 2.0, 3.0]), np.array([10.0, 30.0, 20.0])) == pytest.approx(0.5)
    assert spearman(np.ones(3), np.array([1.0, 2.0, 3.0])) is None
    assert coverage(np.zeros(4), np.ones(4), np.array([0.5, -1.9, 2.5, 1.0])) == 0.75
    scores = predictor_scores(np.array([2.0, 2.0]), np.array([1.0, 3.0]), 2.0, label=np.array([1.0, 0.0]))
    assert scores == {"rmse": 1.0, "ratio_to_constant": 0.5, "spearman": None, "auc": 0.5}


def plane_run(slope_x: float, yaw: float) -> Run:
    rows, cols = np.indices((80, 80))
    terrain = TerrainMap({"elevation": (slope_x * (cols + 0.5) * 0.075).astype(np.float32)}, 0.075)
    n = 20
    zeros = np.zeros(n)
    trajectory = Trajectory(np.arange(n) / 10, np.full(n, 3.0), np.full(n, 3.0), zeros, zeros, zeros,
                            np.full(n, yaw), np.full(n, 0.15))
    return Run("pioneer3at", "plane", "test", terrain, trajectory, {"velocity": np.full(n, 2.0)})


def test_geometric_features_in_the_robot_frame():
    along = dict(zip(FEATURES, pose_features(plane_run(0.2, 0.0))[0]))
    across = dict(zip(FEATURES, pose_features(plane_run(0.2, np.pi / 2))[0]))
    # driving up a 0.2 slope: it pitches; driving across it: it rolls
    assert along["pitch_slope"] == pytest.approx(0.2, abs=1e-4) and along["roll_slope"] == pytest.approx(0, abs=1e-4)
    assert across["roll_slope"] == pytest.approx(0.2, abs=1e-4) and across["pitch_slope"] == pytest.approx(0, abs=1e-4)
    assert along["roughness"] == pytest.approx(0, abs=1e-4) and along["step_up"] > 0.1 > across["step_up"]
    # the fit recovers a linear cost of the features
    features = np.random.default_rng(0).normal(size=(200, len(FEATURES)))
    fitted = LinearGeometric(features, features @ np.arange(len(FEATURES)) + 1.5)
    np.testing.assert_allclose(fitted.predict(features[:5]), features[:5] @ np.arange(len(FEATURES)) + 1.5)


def test_label_baselines_and_calibration_error():
    rng = np.random.default_rng(0)
    features = rng.normal(size=(4000, len(FEATURES)))
    labels = (rng.uniform(size=4000) < 1 / (1 + np.exp(-2.0 * features[:, 2]))).astype(float)
    fitted = Baselines.fit(features, labels)
    assert FEATURES[fitted.feature] == "roughness"              # the one feature the label depends on
    p = fitted.single.predict(features[:, [2]])
    assert ece(p, labels) < 0.03 and abs(p.mean() - labels.mean()) < 0.01
    assert auc(fitted.logistic.predict(features), labels) > 0.8
    assert ece(np.full(10, 0.2), np.array([1.0, 1] + [0] * 8)) == pytest.approx(0.0)
    assert ece(np.full(10, 0.9), np.zeros(10)) == pytest.approx(0.9)


def test_a_reduced_protocol_imports_only_its_pioneer_runs(tmp_path):
    data = shared_data("chavez2018")
    stems = ("custom1_training_2", "rails2_training_3")
    files = pioneer_files(data, tmp_path, stems)
    assert [path.stem for path in files] == sorted(stems)
    assert sorted(path.stem for path in files[0].parent.glob("*.h5")) == sorted(stems)   # the other 158 not imported
    written = [path.stat().st_mtime_ns for path in files]
    assert pioneer_files(data, tmp_path, stems[::-1]) == files                         # imported once
    assert [path.stat().st_mtime_ns for path in files] == written
    assert [path.stem for path in pioneer_files(data, tmp_path, stems[:1])] == [stems[0]]
    with pytest.raises(FormatError, match="no run CSV matches 'nowhere_training_1.csv'"):
        pioneer_files(data, tmp_path, ("nowhere_training_1",))


def test_smoke_protocol_end_to_end(tmp_path, capsys):
    # the smoke preset: the quick protocol's data sets, candidates, folds and members at 2 epochs
    assert SMOKE.datasets == QUICK.datasets and SMOKE.members == QUICK.members and SMOKE.epochs < QUICK.epochs
    data = shared_data("chavez2018")
    out, cache = tmp_path / "out", tmp_path / "cache"
    args = ["experiment", "generalization", "--smoke", "--json", "--workers", "2", "--cache", str(cache),
            "--pioneer-data", str(data), "--out", str(out)]
    assert main(args) == 0
    captured = capsys.readouterr()
    line = json.loads(captured.out.strip().splitlines()[-1])
    assert set(line) == {"pioneer", "scarab2", "spot"}
    assert {name: set(costs) for name, costs in line.items()} == {d.name: set(d.costs) for d in SMOKE.datasets}
    for name, costs in line.items():
        for cost, entry in costs.items():
            if cost == TRAVERSABLE:      # the label's rows: P(not traversable) beside its baselines
                assert set(entry) == set(LABEL_PREDICTORS)
                for scores in entry.values():
                    assert {"auc", "brier", "ece", "n"} <= set(scores) and 0 <= scores["ece"] <= 1
                assert ("vs_stuck_mask" in entry["model"]) == (name != "pioneer")
                # each member's own calibration, the pooled one and the stacks on it, all scored on the held-out poses
                assert set(entry["model"]["calibrations"]) == {"member", "pooled", "stack_roughness", "stack"}
                continue
            assert set(entry) == {"model", "constant", "linear_geometric"}
            for scores in entry.values():
                assert {"rmse", "ratio_to_constant", "spearman"} <= set(scores)
                assert ("auc" in scores) == (name == "pioneer")
                assert scores["rmse"] > 0
            assert entry["constant"]["ratio_to_constant"] == 1.0
            assert 0 <= entry["model"]["coverage_2sigma"] <= 1 and entry["model"]["single_run_max_ratio"] > 0
    assert "generalization: models" in captured.err                     # the progress bars
    table = (out / "TABLE.md").read_text()
    assert "| pioneer | velocity |" in table and "## Outer folds" in table
    assert "## The traversable label" in table
    for name in ("scatter", "calibration", "runs", "costmaps", "reliability"):
        assert (out / f"generalization_{name}.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    results = json.loads((out / "results.json").read_text())
    folds = results["folds"]
    # Pioneer: one outer fold per heightmap; the inner cross-validation never saw the held-out one
    pioneer = [fold for fold in folds if fold["dataset"] == "pioneer" and fold["cost"] == "velocity"]
    assert sorted(t for fold in pioneer for t in fold["test_terrains"]) == [
        "chavez2018:custom1", "chavez2018:rails2", "chavez2018:steps2"]
    for fold in folds:
        if fold["cost"] == TRAVERSABLE:     # the calibration chosen on the fold's training terrain
            check, stack = fold["calibration"]["check"], fold["calibration"]["stack"]
            better = check["poses"] > 0 and check["pooled"]["brier"] < check["member"]["brier"]
            assert fold["calibration"]["chosen"] == (stack["chosen"] if stack["chosen"] != "platt"
                                                     else "pooled" if better else "member")
        assert fold["chosen"] == min(fold["inner_rmse"], key=fold["inner_rmse"].get)
        assert len(fold["members"]) == SMOKE.members
    # a second run trains nothing and prints the same line
    assert main(args) == 0
    again = capsys.readouterr()
    assert json.loads(again.out.strip().splitlines()[-1]) == line
