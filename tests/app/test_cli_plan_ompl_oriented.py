"""`terrex plan --method ompl:*` on heading-aware costmaps: an oriented .npy whose bins differ
(the path follows the cheap heading) and a heading-aware model's costmap of a map."""

from __future__ import annotations

import json

import numpy as np
import pytest

from app.cli.main import main


@pytest.mark.slow  # two anytime plans of up to 3 s
def test_ompl_plans_an_oriented_npy_by_its_heading_bins(tmp_path, capsys):
    costmap = np.ones((16, 30, 40))
    costmap[5:12, :15, :] = 8.0  # headings within 67.5° of −col are dear in rows 0..14
    np.save(tmp_path / "one_way.npy", costmap)
    base = ["plan", "--costmap", str(tmp_path / "one_way.npy"), "--method", "ompl:sorrtstar", "--time-limit", "3",
            "--json"]
    assert main([*base, "--start", "5,3", "--goal", "5,36"]) == 0
    out = json.loads(capsys.readouterr().out)
    assert main([*base, "--start", "5,36", "--goal", "5,3"]) == 0
    back = json.loads(capsys.readouterr().out)
    assert out["found"] and back["found"] and out["headings"] == back["headings"] == 16
    assert out["method"] == "ompl:sorrtstar" and out["objective"] == "cost_distance"
    # the straight way out at cost 1; the way back around the dear band (the grid's: 53), not
    # straight through it (264): a heading-free costmap would cost the same both ways
    assert out["cost"] == pytest.approx(33.0, rel=1e-2) and 1.2 * out["cost"] < back["cost"] < 66.0


@pytest.mark.slow  # OMPL over a 16-heading costmap of simulated runs, and the session's simulated runs (about 2 s of CPU)
def test_ompl_plans_a_heading_aware_models_costmap(sim_run_files, capsys):
    run = sim_run_files["spot"][0]
    base = ["plan", "--map", str(run), "--model", "builtin:geometric", "--robot", "spot", "--start", "10,10",
            "--goal", "60,70", "--unknown-cost", "10", "--json"]
    assert main([*base, "--method", "ompl:rrtconnect", "--seed", "2"]) == 0
    path = json.loads(capsys.readouterr().out)
    assert path["found"] and path["headings"] == 16 and path["method"] == "ompl:rrtconnect"
    assert path["cells"][0] == [10, 10] and path["cells"][-1] == [60, 70]
