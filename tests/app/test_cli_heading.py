"""`terrex train --architecture terrex-fourier-v1` → `terrex eval` → `terrex costmap --heading
min|k|all` (its traversability classifier: tests/app/test_cli_traversable.py)."""

from __future__ import annotations

import json


from tests.testkit.heading_checks import check_cli_heading_costmaps

from app.cli.main import main


def test_train_eval_and_costmaps_of_every_heading(synthetic_run_folder, tmp_path, capsys):
    folder, paths = synthetic_run_folder
    model_dir = tmp_path / "model"
    # --fallback none: the network's own costmaps are what this test reads; scarab2 velocity's default
    # fall-back ("constant") replaces a 2-epoch network that loses to the constant on validation
    # by the constant, which has no heading (tests/costmodel/test_fallback_choice.py tests that rule)
    assert main(["train", "--data", str(folder), "--robot", "scarab2", "--cost", "velocity", "--epochs", "2",
                 "--architecture", "terrex-fourier-v1", "--val-fraction", "0.34", "--fallback", "none",
                 "--out", str(model_dir)]) == 0
    assert "written to" in capsys.readouterr().out
    card = json.loads((model_dir / "card.json").read_text())
    assert card["architecture"]["id"] == "terrex-fourier-v1"
    headings, window = card["headings"], card["window"]

    assert main(["eval", "--model", str(model_dir), "--data", str(paths[0]), "--json"]) == 0
    scores = json.loads(capsys.readouterr().out)
    assert scores["n"] > 0 and scores["rmse"] > 0

    check_cli_heading_costmaps(model_dir, paths[0], tmp_path, capsys, headings, window)
