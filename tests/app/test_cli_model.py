"""`terrex train` → `terrex eval` → `terrex costmap` on run files, and their one-line errors."""

from __future__ import annotations

import json

import numpy as np
import pytest
from tests.testkit.synthetic import synthetic_run

from app.cli.main import main
from costmodel.io.h5files import write_map, write_run


def test_train_eval_costmap(synthetic_run_folder, tmp_path, capsys):
    folder, paths = synthetic_run_folder
    model_dir = tmp_path / "model"
    assert main(["train", "--data", str(folder), "--robot", "scarab2", "--cost", "velocity", "--epochs", "3",
                 "--seed", "1", "--val-fraction", "0.34", "--out", str(model_dir)]) == 0
    out, err = capsys.readouterr()
    assert "written to" in out and "validation RMSE" in out
    assert "3/3" in err                                   # the progress bar ran to the end
    assert {p.name for p in model_dir.iterdir()} >= {"model.safetensors", "card.json", "learning_curve.png"}
    card = json.loads((model_dir / "card.json").read_text())
    assert card["training"]["epochs"] == 3 and len(card["datasets"]) == 3

    assert main(["eval", "--model", str(model_dir), "--data", str(paths[0]), str(paths[1]), "--json"]) == 0
    scores = json.loads(capsys.readouterr().out)
    assert set(scores) == {"rmse", "mape", "n"} and scores["n"] > 0 and scores["rmse"] > 0

    cost_file, png = tmp_path / "cost.npy", tmp_path / "cost.png"
    assert main(["costmap", "--model", str(model_dir), "--map", str(paths[0]), "--out", str(cost_file),
                 "--png", str(png)]) == 0
    summary = json.loads(capsys.readouterr().out)
    costs = np.load(cost_file)
    assert costs.shape == (48, 48) and costs.dtype == np.float32
    # scarab2's velocity default is heading-aware: its window is the footprint 8 + 2 × 3 cells of reach
    assert summary["scored_cells"] == int(np.isfinite(costs).sum()) == (48 - 13) ** 2
    assert png.stat().st_size > 10_000

    map_file = write_map(tmp_path / "map.h5", synthetic_run(9, size=40).map)
    assert main(["costmap", "--model", str(model_dir), "--map", str(map_file), "--out", str(cost_file)]) == 0
    assert np.load(cost_file).shape == (40, 40)


@pytest.mark.slow  # costmaps and plans of two map formats through the CLI (about 1 s)
def test_costmap_and_plan_read_the_native_json_map(synthetic_run_folder, tmp_path, capsys):
    terrain = synthetic_run(11, size=40).map
    h5 = write_map(tmp_path / "map.h5", terrain)
    layers = {name: [[None if np.isnan(v) else float(v) for v in row] for row in terrain.layer(name)]
              for name in terrain.channels}
    native = tmp_path / "map.json"
    native.write_text(json.dumps({"resolution": terrain.resolution, "origin": [terrain.origin_x, terrain.origin_y],
                                  "frame": terrain.frame, "layers": layers}))
    model = ["--model", "builtin:geometric", "--robot", "scarab2"]
    costs = {}
    for name, source in (("h5", h5), ("json", native)):
        out = tmp_path / f"cost_{name}.npy"
        assert main(["costmap", *model, "--map", str(source), "--out", str(out)]) == 0
        costs[name] = np.load(out)
        assert json.loads(capsys.readouterr().out)["shape"] == [40, 40]
    np.testing.assert_array_equal(costs["h5"], costs["json"])
    assert np.isfinite(costs["json"]).any()
    paths = []
    for source in (h5, native):
        assert main(["plan", "--map", str(source), *model, "--start", "0.5,0.5", "--goal", "2.5,2.5", "--world",
                     "--json"]) == 0
        paths.append(json.loads(capsys.readouterr().out))
    assert paths[0]["cost"] == paths[1]["cost"] and paths[0]["cells"] == paths[1]["cells"]
    assert main(["map", "show", str(native), "--png", str(tmp_path / "m.png")]) == 0
    assert json.loads(capsys.readouterr().out)["shape"] == [40, 40]
    (tmp_path / "cloud.pcd").write_text("VERSION 0.7\nFIELDS x y z\n")
    assert main(["costmap", *model, "--map", str(tmp_path / "cloud.pcd"), "--out", str(tmp_path / "c.npy")]) == 1
    assert "a pcd file; this takes a Terrex map or run file (HDF5) or a JSON map" in capsys.readouterr().err


@pytest.mark.parametrize("argv, message", [
    (["eval", "--model", "nowhere", "--data", "nowhere.h5"], "not a model directory"),
    (["train", "--data", "missing_dir", "--robot", "scarab2", "--cost", "velocity", "--out", "x"], "no such file"),
    (["train", "--data", "RUNS", "--robot", "rover", "--cost", "velocity", "--out", "x"], "unknown robot"),
    (["train", "--data", "RUNS", "--robot", "scarab2", "--cost", "velocity", "--channels", "elevation,c",
      "--epochs", "1", "--out", "x"], "no layer 'c'"),
])
def test_bad_input_is_one_error_line(synthetic_run_folder, tmp_path, capsys, argv, message):
    folder, _ = synthetic_run_folder
    argv = [str(folder) if item == "RUNS" else item for item in argv]
    assert main(argv) == 1
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith("terrex: error:") and message in err[0]


def test_recipe_ensemble_sigma_predictions_and_out_of_range(synthetic_run_folder, tmp_path, capsys):
    import csv

    folder, paths = synthetic_run_folder
    model_dir = tmp_path / "ensemble"
    assert main(["train", "--data", str(folder), "--robot", "scarab2", "--cost", "velocity", "--epochs", "2",
                 "--ensemble", "2", "--workers", "1", "--loss", "mse", "--out", str(model_dir)]) == 0
    out = capsys.readouterr().out
    assert "ensemble of 2" in out and "σ floor" in out
    card = json.loads((model_dir / "card.json").read_text())
    assert card["ensemble"]["members"] == 2 and card["ensemble"]["seeds"] == [0, 1]
    assert card["training"]["loss"] == "mse" and card["training"]["feature_range"]
    # σ as a costmap layer; the mean layer is the members' mean
    mean_file, sigma_file, flags_file = tmp_path / "mean.npy", tmp_path / "sigma.npy", tmp_path / "flags.npy"
    assert main(["costmap", "--model", str(model_dir), "--map", str(paths[0]), "--out", str(mean_file)]) == 0
    capsys.readouterr()
    assert main(["costmap", "--model", str(model_dir), "--map", str(paths[0]), "--out", str(sigma_file),
                 "--layer", "sigma", "--out-of-range", str(flags_file)]) == 0
    summary = json.loads(capsys.readouterr().out)
    mean, sigma, flags = np.load(mean_file), np.load(sigma_file), np.load(flags_file)
    assert np.array_equal(np.isnan(mean), np.isnan(sigma)) and np.nanmin(sigma) >= card["ensemble"]["sigma_floor"] - 1e-6
    assert summary["layer"] == "sigma" and summary["out_of_range_cells"] == int(flags.sum())
    # the grid_map formats carry σ as a cost_sigma layer beside the cost
    grid_file = tmp_path / "costmap.json"
    assert main(["costmap", "--model", str(model_dir), "--map", str(paths[0]), "--out", str(grid_file),
                 "--format", "grid_map"]) == 0
    capsys.readouterr()
    message = json.loads(grid_file.read_text())
    layer = {name: np.array([np.nan if v is None else v for v in entry["data"]], dtype=np.float32)
             for name, entry in zip(message["layers"], message["data"])}
    np.testing.assert_allclose(layer["cost_sigma"], sigma[::-1, ::-1].ravel(), rtol=1e-6)
    np.testing.assert_allclose(layer["cost"], mean[::-1, ::-1].ravel(), rtol=1e-6)
    # a map far steeper than any training map is out of range everywhere it is scored
    steep = synthetic_run(0, size=48, poses=300)
    steep.map.layers["elevation"] = steep.map.layers["elevation"] * 50
    steep_file = write_run(tmp_path / "steep.h5", steep)
    assert main(["costmap", "--model", str(model_dir), "--map", str(steep_file), "--out", str(mean_file),
                 "--out-of-range", str(flags_file)]) == 0
    summary = json.loads(capsys.readouterr().out)
    assert summary["out_of_range_cells"] > 0.9 * summary["scored_cells"]
    # --predictions: a header and one row per pose; predicted empty where the pose cannot be scored
    table = tmp_path / "pred.csv"
    assert main(["eval", "--model", str(model_dir), "--data", str(paths[1]), "--predictions", str(table), "--json"]) == 0
    scores = json.loads(capsys.readouterr().out)
    with table.open() as handle:
        rows = list(csv.reader(handle))
    assert rows[0] == ["run", "t", "x", "y", "yaw", "measured", "predicted", "sigma"] and len(rows) == 301
    scored = [row for row in rows[1:] if row[6]]
    assert len(scored) == scores["n"] and all(row[7] for row in scored) and all(not row[7] for row in rows[1:]
                                                                                  if not row[6])
    assert {row[0] for row in rows[1:]} == {"run1"}
    predicted = np.array([float(row[6]) for row in scored])
    measured = np.array([float(row[5]) for row in scored])
    assert np.sqrt(np.mean((predicted - measured) ** 2)) == pytest.approx(scores["rmse"], rel=1e-5)
    # a single model has no σ: the column is empty, and asking for its σ layer is an error
    single = tmp_path / "single"
    assert main(["train", "--data", str(folder), "--robot", "scarab2", "--cost", "velocity", "--epochs", "1",
                 "--out", str(single)]) == 0
    assert main(["eval", "--model", str(single), "--data", str(paths[1]), "--predictions", str(table)]) == 0
    with table.open() as handle:
        assert all(row[7] == "" for row in list(csv.reader(handle))[1:])
    capsys.readouterr()
    assert main(["costmap", "--model", str(single), "--map", str(paths[0]), "--out", str(mean_file),
                 "--layer", "sigma"]) == 1
    assert "no sigma layer" in capsys.readouterr().err
