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


def test_a_tiny_bench_run_is_well_formed(bench, tmp_path, monkeypatch):
    import bench.held_out_choice as held_out_choice
    from bench.path_models import held_out_seeds, train_terrain_seeds
    from bench.stuck_paths import P_MAX_GRID

    settings = bench.Settings(seeds=(7,), pairs=3, size_m=8.0, min_pair_m=3.0, truth_draws=2, train_runs=2,
                              train_duration_s=20.0, train_options={"epochs": 2}, members=2, held_out_terrains=2,
                              cases=(("scarab2", "velocity"), ("spot", "angle")))
    scored: list = []              # (robot, classifier, seed) of every terrain the choices score
    terrain_of = held_out_choice.training_terrain

    def recorded(classifier, robot, seed, *args):
        scored.append((robot, classifier, seed))
        return terrain_of(classifier, robot, seed, *args)

    monkeypatch.setattr(held_out_choice, "training_terrain", recorded)
    result = bench.run_bench(settings, cache=tmp_path / "cache", figures=tmp_path / "figures")
    # the choices: the planning classifier (one per robot, trained on every training run) on the
    # held-out terrains of the training family, i = 2, 3 here: no training run's, no test terrain
    held_out = held_out_seeds(settings)
    assert result["held_out_terrains"] == held_out and len(held_out) == 2
    assert not set(held_out) & (set(train_terrain_seeds(settings)) | set(settings.seeds))
    assert sorted((robot, seed) for robot, _, seed in scored) == [(r, s) for r in ("scarab2", "spot") for s in held_out]
    for robot in ("scarab2", "spot"):
        (classifier,) = {id(c): c for r, c, _ in scored if r == robot}.values()
        assert classifier.cost_method == "traversable"
    for key in ("regret_median", "regret_p90", "stuck_fraction"):
        assert set(result[key]) == {"learned", "learned_k1", "geometric", "shortest", "learned_pmax", "learned_lambda"}
    constrained = result["learned_pmax"]        # bench/stuck_paths.py: every pair planned or refused
    assert constrained["pairs"] == 2 * 3
    for robot in ("scarab2", "spot"):        # p_max chosen on the held-out terrains (bench/held_out_choice.py)
        choice = result["p_max_choice"][robot]
        assert constrained["p_max"][robot] == choice["p_max"] in P_MAX_GRID
        for counts in choice["counts"].values():
            assert counts["pairs"] == result["lambda_choice"][robot]["counts"]["0.0"]["pairs"]   # the same pairs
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
    # a model per case; per robot a classifier and its choices (no cross-fitting classifiers)
    assert len(list((tmp_path / "cache").iterdir())) == 2 + 2 + 2


def alarmed_on_stuck(level: float):
    """A stand-in for the classifier's P layer: ``level`` on the terrain's stuck (bin, cell)s,
    0.02 elsewhere (the terrain is what the stand-in observation gives)."""
    from costmodel.sim import stuck_mask

    def layer(classifier, terrain):
        return np.where(stuck_mask(terrain, "scarab2", 8), level, 0.02)
    return layer


def test_the_rule_follows_the_planning_classifier_s_level_and_a_wrong_setting_loses(monkeypatch):
    """Round 10's failure: p_max chosen for one classifier's level of P (an alarmed one's) and
    applied to another's (the planning classifier's, compressed). Chosen on the held-out terrains
    with the P planned with, p_max sits below that P's level on stuck cells; the p_max an
    alarmed classifier's P would choose gets paths stuck there."""
    import bench.p_max_choice as p_max_choice
    from bench.held_out_choice import choose_settings
    from bench.path_models import Settings, held_out_seeds

    settings = Settings(seeds=(7,), pairs=4, size_m=8.0, min_pair_m=3.0, train_runs=2, held_out_terrains=4)

    def choice(level: float) -> dict:
        monkeypatch.setattr(p_max_choice, "p_stuck_layer", alarmed_on_stuck(level))
        return choose_settings(settings, "scarab2", None, held_out_seeds(settings), None,
                               lambda terrain, robot, seed: terrain, lambda text: None)

    compressed, alarmed = choice(0.08), choice(0.6)
    assert alarmed["p_max"]["p_max"] == 0.5 < 0.6                   # the largest below the alarmed level
    assert compressed["p_max"]["p_max"] == 0.05 < 0.08              # below the compressed level
    counts = compressed["p_max"]["counts"]
    failed = {p: counts[p]["wrong_refusals"] + counts[p]["stuck"] for p in counts}
    assert failed["0.05"] == 0 < counts["0.5"]["stuck"] == failed["0.5"]   # the alarmed choice loses here
    factors = compressed["lambda"]["counts"]
    chosen = factors[str(compressed["lambda"]["factor"])]
    assert chosen["stuck"] < factors["0.0"]["stuck"] and chosen["regret_median"] <= 0.01   # no price: more stuck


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
