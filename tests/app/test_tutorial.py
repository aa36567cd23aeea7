"""docs/tutorial-your-robot.md, run: every `terrex` command of its fenced sh blocks, in order, in
a fresh folder (fewer epochs), then a look at what they made."""

from __future__ import annotations

import json
import re
import shlex
from pathlib import Path

import numpy as np
import pytest

from app.cli.main import main
from costmodel.ros.gridmap import gridmap_from_json
from costmodel.ros.bags import list_topics

TUTORIAL = Path(__file__).resolve().parents[2] / "docs" / "tutorial-your-robot.md"


def tutorial_commands() -> list[list[str]]:
    """The argument lists of the tutorial's `terrex ...` lines, in order."""
    blocks = re.findall(r"```sh\n(.*?)```", TUTORIAL.read_text(encoding="utf-8"), flags=re.S)
    lines = [line.strip() for block in blocks for line in block.splitlines()]
    return [shlex.split(line)[1:] for line in lines if line.startswith("terrex ")]


@pytest.mark.training  # its `terrex train` (a name in the tutorial's text, not in this code)
def test_the_tutorial_runs_as_written(tmp_path, monkeypatch, capsys):
    commands = tutorial_commands()
    assert 9 <= len(commands) <= 12 and commands[0][0] == "simulate"
    monkeypatch.chdir(tmp_path)
    monkeypatch.setenv("XDG_CONFIG_HOME", str(tmp_path / "config"))
    for argv in commands:
        if "--epochs" in argv:
            argv[argv.index("--epochs") + 1] = "2"
        assert main(argv) == 0, argv
    capsys.readouterr()

    assert (tmp_path / "config" / "terrex" / "robots" / "rover.json").is_file()
    card = json.loads((tmp_path / "models" / "rover" / "card.json").read_text())
    assert card["robot"] == "rover" and card["robot_profile"]["footprint"] == [0.5, 0.4]
    assert card["window"] == 8 and card["channels"] == ["elevation"]
    costmap = gridmap_from_json(json.loads((tmp_path / "rover_costmap.json").read_text()))
    assert costmap.channels == ["elevation", "a", "b", "cost"] and np.isfinite(costmap.layer("cost")).mean() > 0.8
    nav2 = json.loads((tmp_path / "rover_nav2.json").read_text())
    assert nav2["metadata"]["size_x"] == costmap.shape[1] and max(nav2["data"]) == 255
    path = json.loads((tmp_path / "rover_path.json").read_text())["poses"]
    start, goal = path[0]["pose"]["position"], path[-1]["pose"]["position"]
    assert abs(start["x"] - 1.5) < 0.075 and abs(goal["y"] - 6.5) < 0.075
    assert {t.name for t in list_topics(tmp_path / "rover_bag")} == {
        "/terrex/map", "/terrex/costmap", "/terrex/nav2_costmap", "/terrex/path"}
    for png in ("rover_costmap.png", "rover_path.png", "models/rover/learning_curve.png"):
        assert (tmp_path / png).stat().st_size > 10_000
