"""The recipe's ``val_split``: validation terrains drawn at random, or matched on the training
target's mean (costmodel.learn.splits.validation_split), as a training and an ensemble's pooled
calibration draw them."""

from __future__ import annotations

import numpy as np
import pytest

import costmodel
from costmodel.core.errors import TerrexError
from costmodel.core.run import Run
from costmodel.core.traversability import TRAVERSABLE
from costmodel.learn.splits import matched_on, split_runs, terrain_of, validation_split
from tests.testkit.synthetic import synthetic_run

RATES = (0.05, 0.1, 0.15, 0.2, 0.45, 0.5, 0.55, 0.6, 0.9, 0.95)   # each terrain's not-traversable share


@pytest.fixture(scope="module")
def runs() -> list[Run]:
    """Ten runs on ten maps whose labels are 1 on a given share of the poses."""
    out = []
    for seed, rate in enumerate(RATES):
        run = synthetic_run(seed, poses=200)
        label = (np.arange(200) < rate * 200).astype(np.float64)
        out.append(Run(run.robot, run.area, run.source, run.map, run.trajectory, {**run.costs, TRAVERSABLE: label},
                       run.c_max))
    return out


def val_rate(val_runs: list[Run]) -> float:
    return float(np.mean(np.concatenate([run.cost(TRAVERSABLE) for run in val_runs])))


def test_the_matched_draw_is_never_further_from_the_whole_rate_and_seeds_still_differ(runs):
    overall = float(np.mean(RATES))
    random_gaps, matched_gaps, drawn = [], [], set()
    for seed in range(20):
        random_val = split_runs(runs, 0.2, seed)[1]
        matched_val = split_runs(runs, 0.2, seed, TRAVERSABLE)[1]
        assert len(matched_val) == len(random_val) == 2
        random_gaps.append(abs(val_rate(random_val) - overall))
        matched_gaps.append(abs(val_rate(matched_val) - overall))
        drawn.add(frozenset(terrain_of(run) for run in matched_val))
        assert split_runs(runs, 0.2, seed, TRAVERSABLE)[1] == matched_val      # seeded
    assert all(m <= r + 1e-12 for m, r in zip(matched_gaps, random_gaps))
    # random seeds draw e.g. the two stickiest terrains; matched ones about the whole's rate
    assert max(matched_gaps) < 0.1 < max(random_gaps) and np.mean(matched_gaps) < np.mean(random_gaps) / 3
    assert len(drawn) > 3                                 # members of an ensemble still validate on different terrain


def test_the_random_draw_is_the_one_before_the_option(runs):
    # the default keeps every existing model's split (a seeded permutation, its first n)
    held = np.random.default_rng(7).permutation(len(runs))[:2]
    assert [run.source for run in split_runs(runs, 0.2, 7)[1]] == [runs[i].source for i in sorted(held)]
    assert validation_split(runs, 0.2, 7, TRAVERSABLE)[2] == "2 of 10 terrains, matched on the mean traversable"


def test_the_option_names_the_training_target_and_an_unknown_one_is_a_clear_error():
    assert matched_on("random", "velocity") is None and matched_on("matched", "velocity") == "velocity"
    with pytest.raises(TerrexError, match="unknown validation split 'stratified'"):
        matched_on("stratified", TRAVERSABLE)


@pytest.mark.slow  # one classifier training (one epoch) and one refused: seconds
def test_a_training_draws_the_validation_terrains_its_pooled_calibration_rederives(runs):
    # an ensemble's pooled calibration (pooled_calibration.pool_members) and the generalization
    # rows (generalization_classify.member_val_runs) redraw a member's validation runs with
    # split_runs: they must be the ones its training held out
    model = costmodel.train(runs, robot="scarab2", cost=TRAVERSABLE, epochs=1, seed=3, val_split="matched",
                            average_cells=True, architecture_id="terrex-cnn-v1")
    assert model.card["training"]["validation_split"] == "2 of 10 terrains, matched on the mean traversable"
    held = [entry["source"] for entry in model.card["datasets"] if entry["role"] == "val"]
    assert held == [run.source for run in split_runs(runs, 0.2, 3, matched_on("matched", TRAVERSABLE))[1]]
    assert held != [run.source for run in split_runs(runs, 0.2, 3)[1]]     # seed 3's random draw differs
    with pytest.raises(TerrexError, match="unknown validation split"):
        costmodel.train(runs, robot="scarab2", cost="velocity", epochs=1, val_split="sorted")
