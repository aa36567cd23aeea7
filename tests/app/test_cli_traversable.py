"""`terrex train --cost traversable` → `terrex eval` (AUC, Brier, ECE; --predictions) →
`terrex costmap` with the p_stuck layer and --lethal-p in every format."""

from __future__ import annotations

import csv
import json

import numpy as np
import pytest

from app.cli.main import main
from costmodel.core.traversability import TRAVERSABLE
from costmodel.io.h5files import read_run
from costmodel.learn.stacking import CANDIDATES
from tests.testkit.files import read_costmap_npy


@pytest.fixture(scope="module")
def stuck_model(sim_run_files, tmp_path_factory):
    model_dir = tmp_path_factory.mktemp("stuck") / "model"
    paths = sim_run_files["scarab2"]
    assert main(["train", "--data", *map(str, paths), "--robot", "scarab2", "--cost", TRAVERSABLE, "--epochs", "4",
                 "--val-fraction", "0.5", "--ensemble", "2", "--workers", "1", "--out", str(model_dir)]) == 0
    return model_dir, paths


def test_a_calibrated_probability_of_not_getting_through(stuck_model, tmp_path, capsys):
    model_dir, paths = stuck_model
    card = json.loads((model_dir / "card.json").read_text())
    assert card["cost_method"] == TRAVERSABLE and card["ensemble"]["members"] == 2
    member = json.loads(next((model_dir / "members").glob("*/card.json")).read_text()) if (
        model_dir / "members").is_dir() else card
    assert member["training"]["loss"] == "bce"
    # the calibration it chose on the members' validation terrains: the Platt map, or a stack kept as data
    choice = card["training"]["calibration"]["stack"]
    assert choice["chosen"] in CANDIDATES and set(choice["left_out_brier"]) <= set(CANDIDATES)
    assert ("stack" in card) == (choice["chosen"] != "platt")
    capsys.readouterr()
    assert main(["eval", "--model", str(model_dir), "--data", *map(str, paths), "--json",
                 "--predictions", str(tmp_path / "p.csv")]) == 0
    scores = json.loads(capsys.readouterr().out)
    assert {"auc", "brier", "ece", "n"} <= set(scores) and scores["n"] > 100
    assert 0 <= scores["brier"] <= 1 and 0 <= scores["ece"] <= 1
    with (tmp_path / "p.csv").open() as handle:
        rows = list(csv.DictReader(handle))
    labels = np.concatenate([read_run(p).cost(TRAVERSABLE) for p in paths])
    measured = [row["measured"] for row in rows]
    assert len(rows) == labels.size
    assert {m for m in measured if m} <= {"0.0", "1.0"} and sum(not m for m in measured) == np.isnan(labels).sum()
    predicted = np.array([float(row["predicted"]) for row in rows if row["predicted"]])
    assert predicted.size > 100 and ((predicted > 0) & (predicted < 1)).all()


def test_p_stuck_layer_and_lethal_p_in_every_format(stuck_model, tmp_path, capsys):
    model_dir, paths = stuck_model
    capsys.readouterr()
    npy = tmp_path / "p.npy"
    assert main(["costmap", "--model", str(model_dir), "--map", str(paths[0]), "--out", str(npy)]) == 0
    assert json.loads(capsys.readouterr().out)["layer"] == "p_stuck"
    p = read_costmap_npy(npy)
    known = np.isfinite(p)
    lethal_p = float(np.quantile(p[known], 0.8))
    out = tmp_path / "nav2.json"
    assert main(["costmap", "--model", str(model_dir), "--map", str(paths[0]), "--out", str(out),
                 "--format", "nav2_costmap", "--lethal-p", str(lethal_p)]) == 0
    nav2 = np.array(json.loads(out.read_text())["data"]).reshape(p.shape)
    np.testing.assert_array_equal(nav2 == 254, known & (p > lethal_p))
    assert (nav2[known & (p <= lethal_p)] <= 252).all() and (nav2[~known] == 255).all()
    out = tmp_path / "occupancy.json"
    assert main(["costmap", "--model", str(model_dir), "--map", str(paths[0]), "--out", str(out),
                 "--format", "occupancy_grid", "--lethal-p", str(lethal_p)]) == 0
    occupancy = np.array(json.loads(out.read_text())["data"]).reshape(p.shape)
    assert (occupancy[known & (p > lethal_p)] == 100).all() and (occupancy[~known] == -1).all()
    out = tmp_path / "grid_map.json"
    assert main(["costmap", "--model", str(model_dir), "--map", str(paths[0]), "--out", str(out),
                 "--format", "grid_map"]) == 0
    assert {"p_stuck", "p_stuck_sigma"} <= set(json.loads(out.read_text())["layers"])
    capsys.readouterr()
    # --lethal-p out of range, or without a traversability model: one error line
    assert main(["costmap", "--model", str(model_dir), "--map", str(paths[0]), "--out", str(npy),
                 "--lethal-p", "1.5"]) == 1
    assert "lethal-p must be a probability" in capsys.readouterr().err


def test_stuck_model_beside_a_cost_model(stuck_model, tmp_path, capsys):
    model_dir, paths = stuck_model
    p_file, out = tmp_path / "p.npy", tmp_path / "nav2.json"
    assert main(["costmap", "--model", str(model_dir), "--map", str(paths[0]), "--out", str(p_file)]) == 0
    p = read_costmap_npy(p_file)
    lethal_p = float(np.nanquantile(p, 0.9))
    common = ["costmap", "--model", "builtin:geometric", "--robot", "scarab2", "--map", str(paths[0]),
              "--stuck-model", str(model_dir)]
    assert main([*common, "--out", str(out), "--format", "nav2_costmap", "--lethal-p", str(lethal_p)]) == 0
    nav2 = np.array(json.loads(out.read_text())["data"]).reshape(p.shape)
    stuck = np.isfinite(p) & (p > lethal_p)
    assert stuck.any() and (nav2[stuck] == 254).all()          # lethal wherever P is above --lethal-p
    assert main([*common, "--out", str(out), "--format", "grid_map"]) == 0
    layers = json.loads(out.read_text())["layers"]
    assert "cost" in layers and "p_stuck" in layers
    capsys.readouterr()
    assert main(["costmap", "--model", "builtin:geometric", "--robot", "scarab2", "--map", str(paths[0]),
                 "--stuck-model", "builtin:geometric", "--out", str(out)]) == 1
    assert "not a traversability model" in capsys.readouterr().err
    assert main(["costmap", "--model", "builtin:geometric", "--robot", "scarab2", "--map", str(paths[0]),
                 "--format", "nav2_costmap", "--lethal-p", "0.5", "--out", str(out)]) == 1
    assert "needs a p_stuck layer" in capsys.readouterr().err


def test_heading_aware_classifier_gives_p_stuck_per_heading_bin(sim_run_files, tmp_path, capsys):
    paths = sim_run_files["scarab2"]
    model_dir = tmp_path / "model"
    assert main(["train", "--data", *map(str, paths), "--robot", "scarab2", "--cost", TRAVERSABLE, "--epochs", "2",
                 "--val-fraction", "0.5", "--architecture", "terrex-fourier-v1", "--ensemble", "2", "--workers", "1",
                 "--out", str(model_dir)]) == 0
    card = json.loads((model_dir / "card.json").read_text())
    assert card["architecture"]["id"] == "terrex-fourier-v1" and card["training"]["calibration"]["method"] == "platt"
    capsys.readouterr()
    every = tmp_path / "p.npy"
    assert main(["costmap", "--model", str(model_dir), "--map", str(paths[0]), "--out", str(every),
                 "--heading", "all"]) == 0
    summary = json.loads(capsys.readouterr().out)
    p = read_costmap_npy(every)
    assert summary["layer"] == "p_stuck" and p.ndim == 3 and p.shape[0] == summary["headings"] > 1
    least = p.min(axis=0)       # NaN where unscored: a cell is scored in every bin or in none
    lethal_p = float(np.nanquantile(least, 0.8))
    out = tmp_path / "nav2.json"
    assert main(["costmap", "--model", str(model_dir), "--map", str(paths[0]), "--out", str(out),
                 "--format", "nav2_costmap", "--lethal-p", str(lethal_p)]) == 0
    nav2 = np.array(json.loads(out.read_text())["data"]).reshape(least.shape)
    # a heading-free format holds the least P over the bins: lethal where no heading gets P ≤ --lethal-p
    np.testing.assert_array_equal(nav2 == 254, np.isfinite(least) & (least > lethal_p))
    one = tmp_path / "p3.npy"
    assert main(["costmap", "--model", str(model_dir), "--map", str(paths[0]), "--out", str(one),
                 "--heading", "3"]) == 0
    np.testing.assert_allclose(read_costmap_npy(one), p[3], rtol=1e-5, atol=1e-6)
    out = tmp_path / "grid_map.json"
    assert main(["costmap", "--model", str(model_dir), "--map", str(paths[0]), "--out", str(out),
                 "--format", "grid_map", "--heading", "3"]) == 0
    assert {"p_stuck", "p_stuck_sigma"} <= set(json.loads(out.read_text())["layers"])


def test_eval_and_predictions_of_a_stacked_classifier_are_its_pose_probabilities(sim_run_files, tmp_path, capsys):
    from tests.testkit.stacked import random_classifier, stack_head

    from costmodel.learn.metrics import classification_scores
    from costmodel.model.stacked import stacked

    model = stacked(random_classifier("fourier", members=2), stack_head({"roughness": 15.0, "step_down": -3.0}), {})
    model_dir = model.save(tmp_path / "stacked")
    paths = sim_run_files["scarab2"]
    capsys.readouterr()
    assert main(["eval", "--model", str(model_dir), "--data", *map(str, paths), "--json",
                 "--predictions", str(tmp_path / "p.csv")]) == 0
    scores = json.loads(capsys.readouterr().out)
    runs = [read_run(p) for p in paths]
    predicted = np.concatenate([model.score_cells(run.map, *run.pose_cells(), yaw=run.trajectory.yaw) for run in runs])
    labels = np.concatenate([run.cost(TRAVERSABLE) for run in runs])
    assert scores == pytest.approx(classification_scores(predicted, labels)) and scores["n"] > 100
    with (tmp_path / "p.csv").open() as handle:
        rows = list(csv.DictReader(handle))
    written = np.array([float(row["predicted"]) if row["predicted"] else np.nan for row in rows])
    np.testing.assert_allclose(written, predicted, rtol=1e-6)
    assert all(row["sigma"] for row, p in zip(rows, predicted) if np.isfinite(p))   # the members' spread
