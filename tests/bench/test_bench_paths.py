"""bench/paths.py on a tiny setting: the figures it reports are well formed and honest (regret
against the oracle on the truth is never negative; the oracle's own regret is 0)."""

from __future__ import annotations

import importlib.util
import sys
from pathlib import Path

import numpy as np
import pytest

pytestmark = pytest.mark.training  # bench/paths.py trains its models (loaded from its file: no name to derive it from)
ROOT = Path(__file__).resolve().parents[2]


@pytest.fixture(scope="module")
def bench():
    spec = importlib.util.spec_from_file_location("bench_paths", ROOT / "bench" / "paths.py")
    module = importlib.util.module_from_spec(spec)
    sys.modules[spec.name] = module          # dataclasses look their module up
    spec.loader.exec_module(module)
    return module


def test_path_stuck_reads_the_step_s_heading_bin():
    from bench.pairs import path_stuck

    stuck = np.zeros((8, 3, 3), dtype=bool)
    stuck[0, 1, 1] = True                                    # stuck at the centre heading +x only
    assert path_stuck(stuck, np.array([[1, 0], [1, 1], [1, 2]]))       # along +x
    assert not path_stuck(stuck, np.array([[0, 1], [1, 1], [2, 1]]))   # along +y
    assert not path_stuck(stuck, np.array([[1, 2], [1, 1], [1, 0]]))   # along -x


def test_a_tiny_bench_run_is_well_formed(bench, tmp_path):
    from bench.stuck_paths import P_MAX_GRID

    settings = bench.Settings(seeds=(7,), pairs=3, size_m=8.0, min_pair_m=3.0, truth_draws=2, train_runs=2,
                              train_duration_s=20.0, train_options={"epochs": 2}, members=2,
                              cases=(("scarab2", "velocity"), ("spot", "angle")))
    result = bench.run_bench(settings, cache=tmp_path / "cache", figures=tmp_path / "figures")
    for key in ("regret_median", "regret_p90", "stuck_fraction"):
        assert set(result[key]) == {"learned", "learned_k1", "geometric", "shortest", "learned_pmax", "learned_lambda"}
    constrained = result["learned_pmax"]        # bench/stuck_paths.py: every pair planned or refused
    assert constrained["pairs"] == 2 * 3
    for robot in ("scarab2", "spot"):        # p_max chosen on the training terrains (bench/p_max_choice.py)
        choice = result["p_max_choice"][robot]
        assert constrained["p_max"][robot] == choice["p_max"] in P_MAX_GRID
        for counts in choice["counts"].values():
            assert 0 <= counts["wrong_refusals"] <= counts["refused"] <= counts["pairs"]
            assert counts["refused"] + counts["stuck"] <= counts["pairs"]
        failed = {float(p): counts["wrong_refusals"] + counts["stuck"] for p, counts in choice["counts"].items()}
        assert failed[choice["p_max"]] == min(failed.values())
    assert result["refused_fraction"]["learned_pmax"] == constrained["refused"] / 6
    priced = result["learned_lambda"]           # λ·P/(1 − P), λ's factor per case from bench/lambda_choice.py
    assert priced["pairs"] == 2 * 3
    for robot, choice in result["lambda_choice"].items():
        assert priced["failure_factor"][robot] == choice["factor"]
        assert all(counts["stuck"] <= counts["pairs"] for counts in choice["counts"].values())
    assert 0 <= constrained["refused_where_oracle_stuck"] <= constrained["refused"]
    assert result["pairs"] == 3 and result["terrains"] == [7] and result["seconds"] > 0
    assert result["oracle_regret_max"] == pytest.approx(0.0, abs=1e-9)
    assert result["regret_median"]["learned_k1"] >= -1e-9                     # the ensemble's σ: κ = 1 planned
    assert result["sigma"] == "available" and result["paths"]["learned_k1"] == 2 * 3
    assert [(c["robot"], c["cost"]) for c in result["cases"]] == [("scarab2", "velocity"), ("spot", "angle")]
    for case in result["cases"]:
        assert case["paths"] == 3
        for name in ("learned", "geometric", "shortest"):
            assert case["regret_median"][name] >= -1e-9 and case["regret_p90"][name] >= case["regret_median"][name]
        assert set(case["rmse"]) == {"learned", "constant", "floor", "floor_pose"}
        rmse = case["rmse"]
        gap = (rmse["learned"] - rmse["floor"]) / (rmse["constant"] - rmse["floor"])
        assert case["floor_gap"] == pytest.approx(gap)
        assert rmse["floor_pose"] < rmse["constant"]          # the truth knows more than the mean
    assert all(Path(path).exists() for path in result["figures"])
    # a model per case; per robot a classifier, a cross-fitting classifier per training run (fewer runs
    # than bench/p_max_choice.py's folds), its p_max choice and its λ choice
    assert len(list((tmp_path / "cache").iterdir())) == 2 + 2 + 2 * 2 + 2 + 2


def test_floor_figures_score_any_model_at_each_pose_s_yaw(bench):
    """floor_figures takes models with score_cells (a constant one here): its RMSE is the
    constant's, its floor gap 1."""
    from costmodel.core.robots import get_robot

    class Constant:
        cost_method, window = "angle", get_robot("spot").window

        def score_cells(self, terrain, rows, cols, yaw):
            assert np.shape(yaw) == np.shape(rows)
            return np.full(rows.shape, 1.2, dtype=np.float32)

    settings = bench.Settings(seeds=(7,), size_m=8.0, truth_draws=2)
    (case,) = bench.floor_figures({("spot", "angle"): (Constant(), 1.2)}, settings)
    assert case["rmse"]["learned"] == pytest.approx(case["rmse"]["constant"], rel=1e-5)
    assert case["floor_gap"] == pytest.approx(1.0, abs=1e-4) and case["floor_gap_pose"] == pytest.approx(1.0, abs=1e-4)
