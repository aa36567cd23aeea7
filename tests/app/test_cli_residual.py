"""`terrex train --architecture terrex-residual-v1` → `terrex eval` → `terrex costmap --heading
min|k|all` in every output format (``--heading all``: npy only, a clear error in the others)."""

from __future__ import annotations

import json


import pytest

from tests.testkit.heading_checks import check_cli_heading_costmaps

from app.cli.main import main
from app.cli.model_cmd import COSTMAP_FORMATS


@pytest.mark.slow  # a 2-epoch training, then 13 costmaps
def test_train_eval_and_costmaps_of_every_heading_and_format(synthetic_run_folder, tmp_path, capsys):
    folder, paths = synthetic_run_folder
    model_dir = tmp_path / "model"
    assert main(["train", "--data", str(folder), "--robot", "scarab2", "--cost", "velocity", "--epochs", "2",
                 "--architecture", "terrex-residual-v1", "--val-fraction", "0.34", "--out", str(model_dir)]) == 0
    assert "written to" in capsys.readouterr().out
    card = json.loads((model_dir / "card.json").read_text())
    assert card["architecture"]["id"] == "terrex-residual-v1" and len(card["architecture"]["linear"]["weights"]) == 9
    headings, window = card["headings"], card["window"]

    assert main(["eval", "--model", str(model_dir), "--data", str(paths[0]), "--json"]) == 0
    scores = json.loads(capsys.readouterr().out)
    assert scores["n"] > 0 and scores["rmse"] > 0

    check_cli_heading_costmaps(model_dir, paths[0], tmp_path, capsys, headings, window)
    for fmt in COSTMAP_FORMATS[1:]:
        for heading in ("3", "all"):
            out = tmp_path / f"cost_{heading}.{fmt}"
            code = main(["costmap", "--model", str(model_dir), "--map", str(paths[0]), "--heading", heading,
                         "--format", fmt, "--out", str(out)])
            printed = capsys.readouterr()
            if heading == "all":    # K × H × W: npy only, one clear line
                assert code == 1 and printed.err.startswith("terrex: error: --heading all gives K x H x W")
            else:
                assert code == 0 and out.stat().st_size > 0, (fmt, printed.err)
