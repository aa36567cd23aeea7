"""The checks every heading-aware architecture's costmaps pass, shared by the tests of
``terrex-fourier-v1`` and ``terrex-residual-v1``: through the CLI (``terrex costmap --heading
all|3|min``, each .npy read as outside input is) and through a running service (a map uploaded,
the robot's default costmap at ``heading=all``, a bin and the least, a plan on its bins)."""

from __future__ import annotations

import json
from pathlib import Path

import httpx
import numpy as np
from tests.testkit.files import read_costmap_npy
from tests.testkit.service import npy

from app.cli.main import main

HEADINGS = 16   # K of a default heading-aware model's card


def check_cli_heading_costmaps(model_dir: Path, map_path: Path, tmp_path: Path, capsys, headings: int,
                               window: int) -> None:
    """``terrex costmap`` of ``model_dir`` on the 48² run ``map_path`` at every heading, one bin and the
    least: the shapes, the scored cells, the bin and the least as the whole stack says, and that
    the heading matters."""
    costs = {}
    for heading in ("all", "3", "min"):
        out = tmp_path / f"cost_{heading}.npy"
        assert main(["costmap", "--model", str(model_dir), "--map", str(map_path), "--heading", heading,
                     "--out", str(out)]) == 0
        assert json.loads(capsys.readouterr().out)["headings"] == headings
        costs[heading] = read_costmap_npy(out)
    assert costs["all"].shape == (headings, 48, 48)
    assert np.isfinite(costs["min"]).sum() == (48 - window + 1) ** 2
    np.testing.assert_allclose(costs["3"], costs["all"][3], rtol=1e-6)
    np.testing.assert_allclose(costs["min"], costs["all"].min(axis=0), rtol=1e-6)
    assert not np.allclose(costs["all"][0], costs["all"][headings // 4], equal_nan=True)   # the heading matters


def check_served_heading_default(client: httpx.Client, robot: str, run_path: Path) -> None:
    """``robot``'s default model (version 1, :data:`HEADINGS` bins) serves ``run_path``'s map: the
    stack at ``heading=all``, the least and bin 4 agree with it, the costs see the heading, and a
    plan between two scored cells runs on the bins."""
    map_id = client.post("/v1/maps", files={"file": (run_path.name, run_path.read_bytes())}).json()["id"]
    made = client.post("/v1/costmaps", json={"map_id": map_id, "robot": robot})
    assert made.status_code == 201, made.text
    info = made.json()
    assert info["model"] == f"{robot}@1" and info["headings"] == HEADINGS
    link = f"/v1/costmaps/{info['id']}"
    every = npy(client.get(f"{link}?format=npy&heading=all"))
    least = npy(client.get(f"{link}?format=npy"))
    assert every.shape == (HEADINGS, *least.shape)
    scored = np.isfinite(least)
    assert scored.mean() > 0.5
    np.testing.assert_allclose(least[scored], every.min(axis=0)[scored], rtol=1e-6)
    assert not np.allclose(every[0][scored], every[4][scored])      # the costs see the heading
    np.testing.assert_allclose(npy(client.get(f"{link}?format=npy&heading=4")), every[4], rtol=1e-6)
    rows, cols = np.nonzero(scored)
    pick = np.random.default_rng(0).choice(rows.size, 2, replace=False)
    start, goal = ({"x": (cols[k] + 0.5) * 0.075, "y": (rows[k] + 0.5) * 0.075} for k in pick)
    plan = client.post("/v1/plans", json={"map_id": map_id, "robot": robot, "start": start, "goal": goal,
                                          "unknown_cost": 10})
    assert plan.status_code == 200, plan.text
    assert plan.json()["headings"] == HEADINGS and plan.json()["model"] == f"{robot}@1"
