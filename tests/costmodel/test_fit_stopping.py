"""Two rules of the training loop that read its validation history: the learning-rate cut on a
plateau (``lr_plateau``: when it cuts, read off the history; a plateau never reached changes
nothing) and early stopping on a trailing mean (``stop_smoothing``: the epoch it keeps and when
it stops, read off the history; the kept weights are that epoch's), whose window is chosen per
robot and cost by default (``recipe.DEFAULT_STOP_SMOOTHING``)."""

from __future__ import annotations

import pytest
import torch

import costmodel
from costmodel.core.errors import TerrexError
from costmodel.learn import fit as fit_module
from costmodel.learn.fit import best_epoch, fit
from costmodel.learn.recipe import (AUTO, DEFAULT_RECIPE, DEFAULT_STOP_SMOOTHING, LR_PLATEAU_FACTOR,
                                   stop_smoothing_for)
from costmodel.model.features import feature_channels
from costmodel.model.network import ARCHITECTURE_ID, CostNet
from costmodel.model.samples import extract_samples
from tests.testkit.synthetic import synthetic_run

CHANNELS = ["elevation", "a", "b"]
LR = 1e-2


@pytest.fixture(scope="module")
def samples():
    def of(*seeds: int):
        return extract_samples([synthetic_run(seed, poses=200) for seed in seeds], channels=CHANNELS, window=8,
                               cost="velocity")
    return of(0, 1), of(2)


def trained(samples, epochs: int, **options) -> tuple[dict[str, torch.Tensor], list[dict]]:
    torch.manual_seed(0)      # the same initial weights for every training
    network = CostNet(feature_channels(CHANNELS))
    train, val = samples
    history = fit(network, train, val, epochs=epochs, batch_size=64, seed=3, lr=LR, loss="mse", **options)
    return network.state_dict(), history


def expected_rates(val_rmse: list[float], plateau: int) -> list[float]:
    """The learning rate after each epoch's validation: cut once more than ``plateau`` epochs in
    a row have not lowered the best validation RMSE so far, the count then starting again."""
    rate, best, bad, rates = LR, float("inf"), 0, []
    for value in val_rmse:
        if value < best:
            best, bad = value, 0
        else:
            bad += 1
        if bad > plateau:
            rate, bad = rate * LR_PLATEAU_FACTOR, 0
        rates.append(rate)
    return rates


@pytest.mark.slow  # two small trainings of 12 epochs: about 2-4 s
def test_the_rate_is_cut_after_each_plateau_of_the_validation_rmse(samples, monkeypatch):
    seen: list[float] = []

    class Recording(torch.optim.lr_scheduler.ReduceLROnPlateau):
        def step(self, metrics, epoch=None):
            super().step(metrics)
            seen.append(self.optimizer.param_groups[0]["lr"])

    monkeypatch.setattr(fit_module.torch.optim.lr_scheduler, "ReduceLROnPlateau", Recording)
    state, history = trained(samples, 12, lr_plateau=1)
    rates = expected_rates([entry["val_rmse"] for entry in history], plateau=1)
    assert seen == pytest.approx(rates, rel=1e-12)
    assert rates[-1] < LR        # the history did plateau, so the rule was exercised
    monkeypatch.undo()
    plain, _ = trained(samples, 12)
    assert not torch.allclose(state["body.dense2.weight"], plain["body.dense2.weight"])


@pytest.mark.slow  # two small trainings: about 1-2 s
def test_a_plateau_never_reached_leaves_the_training_as_it_was(samples):
    plain, plain_history = trained(samples, 4)
    never, history = trained(samples, 4, lr_plateau=100)
    assert history == plain_history
    assert all(torch.equal(plain[key], value) for key, value in never.items())


@pytest.mark.slow  # two small trainings of up to 40 epochs: about 3-6 s
def test_smoothed_stopping_keeps_the_epoch_ending_the_best_mean_and_stops_patience_epochs_after_it(samples):
    smoothing, patience = 3, 4
    state, history = trained(samples, 40, patience=patience, stop_smoothing=smoothing)
    values = [entry["val_rmse"] for entry in history]
    means = {end: sum(values[end - smoothing:end]) / smoothing for end in range(smoothing, len(values) + 1)}
    kept = min(means, key=lambda end: (means[end], end))
    assert best_epoch(history, smoothing) == kept
    assert len(history) == kept + patience < 40          # it did stop early, patience epochs after the best
    # the trajectory up to there is the plain loop's: trained for exactly `kept` epochs it ends on the kept weights
    replay, _ = trained(samples, kept)
    assert all(torch.equal(replay[key], value) for key, value in state.items())
    # fewer epochs than the window: its mean over all of them, so the last epoch's weights
    short, history = trained(samples, 2, patience=patience, stop_smoothing=smoothing)
    assert best_epoch(history, smoothing) == 2
    assert all(torch.equal(replay_value, short[key]) for key, replay_value in trained(samples, 2)[0].items())


def test_bad_stopping_options_are_clear_errors(samples):
    network = CostNet(feature_channels(CHANNELS))
    with pytest.raises(TerrexError, match="lr plateau"):
        fit(network, samples[0], samples[1], epochs=1, lr_plateau=0)
    with pytest.raises(TerrexError, match="stop smoothing"):
        fit(network, samples[0], samples[1], epochs=1, stop_smoothing=0)


def test_auto_smoothing_is_the_robots_window_for_the_cost_and_a_named_one_is_kept():
    assert DEFAULT_RECIPE.stop_smoothing == AUTO
    assert stop_smoothing_for(AUTO, "scarab2", "velocity") == DEFAULT_STOP_SMOOTHING[("scarab2", "velocity")] == 10
    assert stop_smoothing_for(AUTO, "scarab2", "slope") == stop_smoothing_for(AUTO, "my-custom-robot", "velocity") == 1
    assert stop_smoothing_for(3, "scarab2", "velocity") == 3


@pytest.mark.parametrize(("cost", "given", "window"), [("velocity", {}, 10), ("slope", {}, 1),
                                                       ("velocity", {"stop_smoothing": 2}, 2)])
def test_a_training_records_the_window_it_stopped_on(cost, given, window):
    runs = [synthetic_run(seed, size=40, poses=200) for seed in range(5)]
    model = costmodel.train(runs, robot="scarab2", cost=cost, epochs=1, seed=0, architecture_id=ARCHITECTURE_ID,
                            **given)
    assert model.card["training"]["stop_smoothing"] == window
