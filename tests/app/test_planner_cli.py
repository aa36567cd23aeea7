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


def failure_layers(tmp_path):
    """A costmap whose cheap middle row is likely to get the robot stuck, as .npy files and as a
    grid_map JSON with a ``p_stuck`` layer beside ``cost``."""
    from costmodel.core.terrain_map import TerrainMap
    from costmodel.ros.outputs import gridmap_message

    costmap = np.full((5, 9), 2.0)
    costmap[2, :] = 1.0
    p_stuck = np.full(costmap.shape, 0.05)
    p_stuck[2, 1:-1] = 0.6
    np.save(tmp_path / "cost.npy", costmap)
    np.save(tmp_path / "p.npy", p_stuck)
    terrain = TerrainMap(layers={"elevation": np.zeros(costmap.shape)}, resolution=0.5)
    message = gridmap_message(terrain, {"cost": costmap, "p_stuck": p_stuck})
    (tmp_path / "cost.json").write_text(json.dumps(message))
    return costmap, p_stuck


@pytest.mark.parametrize("source", ["npy", "grid_map"])
def test_p_max_keeps_the_path_off_likely_stuck_cells_and_states_p_through(tmp_path, capsys, source):
    import planner

    costmap, p_stuck = failure_layers(tmp_path)
    given = (["--costmap", str(tmp_path / "cost.npy"), "--p-stuck", str(tmp_path / "p.npy")] if source == "npy"
             else ["--costmap", str(tmp_path / "cost.json")])
    base = ["plan", *given, "--start", "2,0", "--goal", "2,8", "--json"]
    assert main(base) == 0
    free = json.loads(capsys.readouterr().out)
    assert all(row == 2 for row, _ in free["cells"]) and free["p_through"] == pytest.approx(0.95 ** 2 * 0.4 ** 7)
    assert main([*base, "--p-max", "0.5"]) == 0
    safe = json.loads(capsys.readouterr().out)
    assert not any(p_stuck[r, c] > 0.5 for r, c in safe["cells"]) and safe["cost"] > free["cost"]
    expected = planner.plan(costmap, (2, 0), (2, 8), p_stuck=p_stuck, p_max=0.5)
    assert safe["cost"] == pytest.approx(expected.cost) and safe["p_through"] == pytest.approx(expected.p_through)
    assert main([*base, "--failure-cost", "10"]) == 0
    priced = json.loads(capsys.readouterr().out)
    assert priced["cost"] == pytest.approx(planner.plan(costmap, (2, 0), (2, 8), p_stuck=p_stuck,
                                                        failure_cost=10.0).cost)


def test_failure_options_without_p_stuck_are_one_error_line(tmp_path, capsys):
    failure_layers(tmp_path)
    for flag in (["--p-max", "0.3"], ["--failure-cost", "2"]):
        assert main(["plan", "--costmap", str(tmp_path / "cost.npy"), "--start", "2,0", "--goal", "2,8", *flag]) == 1
        err = capsys.readouterr().err.strip().splitlines()
        assert len(err) == 1 and err[0].startswith(f"terrex: error: {flag[0]} acts on the costmap's p_stuck layer")
    assert main(["plan", "--costmap", str(tmp_path / "cost.npy"), "--p-stuck", str(tmp_path / "p.npy"),
                 "--start", "2,0", "--goal", "2,8", "--p-max", "1.5"]) == 1
    assert "p_max must be a probability in [0, 1]" in capsys.readouterr().err


def test_several_starts_print_one_path_each_from_one_field(costmap_file, capsys):
    import planner

    path, costmap = costmap_file
    starts = [(0, 0), (29, 0), (5, 30)]
    args = [arg for start in starts for arg in ("--start", f"{start[0]},{start[1]}")]
    assert main(["plan", "--costmap", str(path), *args, "--goal", "29,39", "--json"]) == 0
    lines = [json.loads(line) for line in capsys.readouterr().out.splitlines()]
    assert [line["start"] for line in lines] == [list(s) for s in starts]
    for start, line in zip(starts, lines):
        assert line["cost"] == pytest.approx(planner.plan(costmap, start, (29, 39)).cost, rel=1e-12)
        assert line["cells"][0] == list(start) and line["cost_to_go"] == "computed"
    assert main(["plan", "--costmap", str(path), *args, "--goal", "29,39"]) == 0
    assert len(capsys.readouterr().out.splitlines()) == 3
