"""`terrex plan`: JSON, PNG, exit status and one-line errors."""

from __future__ import annotations

import json

import numpy as np
import pytest

from app.cli.main import main


@pytest.fixture
def costmap_file(tmp_path):
    costmap = np.random.default_rng(0).uniform(1.0, 10.0, size=(30, 40))
    costmap[10:20, 15] = np.nan
    path = tmp_path / "cost.npy"
    np.save(path, costmap)
    return path, costmap


def test_plan_prints_json_and_draws_png(costmap_file, tmp_path, capsys):
    path, costmap = costmap_file
    png = tmp_path / "out" / "plan.png"
    status = main(["plan", "--costmap", str(path), "--start", "0,0", "--goal", "29,39",
                   "--objective", "cost_distance", "--no-corner-cutting", "--json", "--png", str(png)])
    assert status == 0
    result = json.loads(capsys.readouterr().out)
    assert result["found"] and result["objective"] == "cost_distance"
    assert result["cells"][0] == [0, 0] and result["cells"][-1] == [29, 39]
    import planner

    expected = planner.plan(costmap, (0, 0), (29, 39), objective="cost_distance", corner_cutting=False)
    assert result["cost"] == pytest.approx(expected.cost, rel=1e-12)
    assert png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


def test_plan_without_json_prints_one_summary_line(costmap_file, capsys):
    path, _ = costmap_file
    assert main(["plan", "--costmap", str(path), "--start", "0,0", "--goal", "5,5"]) == 0
    out = capsys.readouterr().out.strip().splitlines()
    assert len(out) == 1 and out[0].startswith("path of ")


def test_no_path_exits_non_zero_with_the_reason(tmp_path, capsys):
    costmap = np.ones((3, 3))
    costmap[:, 1] = np.nan
    np.save(tmp_path / "wall.npy", costmap)
    assert main(["plan", "--costmap", str(tmp_path / "wall.npy"), "--start", "0,0", "--goal", "0,2"]) == 1
    assert "no path" in capsys.readouterr().err


@pytest.mark.parametrize("make, args, message", [
    (None, ["--start", "0,0", "--goal", "1,1"], "No such file or directory"),
    (lambda p: np.save(p, np.ones((2, 2, 2, 2))), ["--start", "0,0", "--goal", "1,1"],
     "2-D [H, W] or 3-D [K, H, W] array"),
    (lambda p: p.write_bytes(b"not numpy"), ["--start", "0,0", "--goal", "1,1"], "not a .npy file"),
    (lambda p: np.save(p, np.ones((4, 4))), ["--start", "0,0", "--goal", "4,0"], "off the map"),
    (lambda p: np.save(p, np.ones((4, 4))), ["--start", "0,0", "--goal", "1,1", "--method", "x"],
     "unknown method"),
])
def test_bad_input_is_one_error_line(tmp_path, capsys, make, args, message):
    path = tmp_path / "cost.npy"
    if make:
        make(path)
    assert main(["plan", "--costmap", str(path), *args]) == 1
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith("terrex: error: ") and message in err[0]


def test_cli_offers_exactly_the_planners_objectives(costmap_file, capsys):
    from planner.objectives import OBJECTIVES

    path, _ = costmap_file
    for objective in OBJECTIVES:
        assert main(["plan", "--costmap", str(path), "--start", "0,0", "--goal", "5,5",
                     "--objective", objective, "--json"]) == 0
        assert json.loads(capsys.readouterr().out)["objective"] == objective
    with pytest.raises(SystemExit):
        main(["plan", "--costmap", str(path), "--start", "0,0", "--goal", "5,5", "--objective", "length"])
    assert "invalid choice: 'length'" in capsys.readouterr().err
