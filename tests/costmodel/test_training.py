"""Training and evaluation: samples, determinism, learning, the card, freezing, the learning curve."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest
import torch

import costmodel
from costmodel.core.errors import TerrexError
from costmodel.model.features import feature_channels
from costmodel.model.network import ARCHITECTURE_ID, CostNet
from costmodel.core.run import Run
from costmodel.model.samples import extract_samples
from costmodel.learn.augment import GROUPS, transform
from costmodel.model.features import compute_features
from costmodel.learn.cards import run_digest
from costmodel.learn.fit import fit
from costmodel.learn.metrics import rmse
from costmodel.learn.recipe import DEFAULT_RECIPE, THESIS_RECIPE, TRAIN_OPTIONS
from costmodel.learn.splits import split_runs, terrain_of, validation_split
from costmodel.render import plot_learning_curve
from tests.testkit.synthetic import RESOLUTION, synthetic_run



@pytest.fixture(scope="module")
def runs() -> list[Run]:
    return [synthetic_run(seed) for seed in range(8)]


def weights(model) -> dict[str, torch.Tensor]:
    return {name: tensor.clone() for name, tensor in model.network.state_dict().items()}


def test_samples_take_the_window_centred_on_each_pose_and_count_what_is_dropped():
    run = synthetic_run(0, size=40, poses=300)
    run.map.layers["elevation"][15:25, 15:25] = np.nan
    costs = run.costs["velocity"]
    costs[:3] = [np.nan, 0.0, -1.0]
    samples = extract_samples([run], channels=["elevation", "a", "b"], window=8, cost="velocity")
    dropped = samples.dropped
    assert dropped["bad_cost"] == 3
    rows, cols = run.pose_cells()
    off = (rows < 4) | (cols < 4) | (rows > 40 - 4) | (cols > 40 - 4)
    assert dropped["off_map"] == int(off[3:].sum())
    assert dropped["unknown"] > 0
    assert len(samples) + sum(dropped.values()) == 300
    assert samples.features.shape == (len(samples), 5, 7, 7) and samples.channels == feature_channels(
        ["elevation", "a", "b"])
    averaged = extract_samples([run], channels=["elevation", "a", "b"], window=8, cost="velocity", average_cells=True)
    assert len(averaged) < len(samples)


def test_split_is_by_whole_runs_and_seeded(runs):
    train_runs, val_runs = split_runs(runs, 0.25, seed=3)
    assert len(val_runs) == 2 and len(train_runs) == 6
    assert not {id(r) for r in train_runs} & {id(r) for r in val_runs}
    assert [r.source for r in split_runs(runs, 0.25, seed=3)[1]] == [r.source for r in val_runs]
    assert split_runs(runs[:1], 0.25, seed=3) == (runs[:1], [])


@pytest.fixture(scope="module")
def short_training(runs):
    """2 epochs of scarab2's default on 3 runs, seed 5 (read by the determinism and curve tests)."""
    return costmodel.train(runs[:3], robot="scarab2", cost="velocity", epochs=2, seed=5)


def test_training_is_deterministic_for_a_seed(runs, short_training):
    first = short_training
    second = costmodel.train(runs[:3], robot="scarab2", cost="velocity", epochs=2, seed=5)
    other = costmodel.train(runs[:3], robot="scarab2", cost="velocity", epochs=2, seed=6)
    assert first.card["weights_sha256"] == second.card["weights_sha256"]
    assert first.card["learning_curve"] == second.card["learning_curve"]
    assert first.card["weights_sha256"] != other.card["weights_sha256"]


def test_training_learns_a_learnable_cost(runs):
    seen = []
    # 20 epochs: scarab2's default, terrex-fourier-v1, trains on map crops with a window symmetry per
    # group of 32 consecutive samples (costmodel.learn.crops), slower per epoch on 6 runs this small
    # (after 12 epochs 0.45 x the constant's RMSE, after 20 0.33 x; every window alone: 0.32 x after 12)
    # (stop_smoothing 1: the epoch kept is the one of the lowest validation RMSE; scarab2 velocity's
    # default, a 10-epoch trailing mean, is tested in tests/costmodel/test_fit_stopping.py)
    model = costmodel.train(runs[:6], robot="scarab2", cost="velocity", epochs=20, seed=0, val_runs=runs[6:],
                            progress=seen.append, lr=3e-3, stop_smoothing=1)
    curve = model.card["learning_curve"]
    assert [entry["epoch"] for entry in seen] == list(range(1, 21)) and seen[-1]["epochs"] == 20
    assert curve["loss"][-1] < 0.6 * curve["loss"][0]
    measured = np.concatenate([run.cost("velocity") for run in runs[6:]])
    train_mean = np.concatenate([run.cost("velocity") for run in runs[:6]]).mean()
    baseline = rmse(np.full_like(measured, train_mean), measured)
    scores = costmodel.evaluate(model, runs[6:])
    assert scores["rmse"] < 0.4 * baseline
    # the recipe restores the best epoch's weights (the lowest validation RMSE), then shrinks toward
    # the constant only as far as the validation runs ask
    best, fallback = model.card["training"]["best_epoch"], model.card["training"]["fallback"]
    assert curve["val_rmse"][best - 1] == min(curve["val_rmse"])
    assert fallback["val_rmse_network"] == pytest.approx(curve["val_rmse"][best - 1], rel=1e-5)
    assert scores["rmse"] == pytest.approx(fallback["val_rmse_kept"], rel=1e-5) and fallback["alpha"] > 0.5
    assert fallback["used"] is False


def test_evaluate_agrees_with_scoring_the_pose_cells(runs):
    model = costmodel.train(runs[:2], robot="scarab2", cost="velocity", epochs=1, seed=0, architecture_id=ARCHITECTURE_ID)
    run = runs[7]
    rows, cols = run.pose_cells()
    predicted = model.score_cells(run.map, rows, cols)
    scored = np.isfinite(predicted)
    measured = run.cost("velocity")[scored]
    scores = costmodel.evaluate(model, [run])
    assert scores["n"] == int(scored.sum())
    assert scores["rmse"] == pytest.approx(rmse(predicted[scored], measured), rel=1e-5)
    assert scores["mape"] == pytest.approx(100 * np.mean(np.abs(measured - predicted[scored]) / measured), rel=1e-5)


def test_card_records_training(runs):
    model = costmodel.train(runs[:4], robot="scarab2", cost="slope", epochs=3, seed=1, val_fraction=0.25,
                            batch_size=128, name="probe", architecture_id=ARCHITECTURE_ID)
    card = model.card
    assert card["name"] == "probe" and card["robot"] == "scarab2" and card["cost_method"] == "slope"
    assert card["channels"] == ["elevation", "a", "b"] and card["window"] == 8 and card["resolution"] == RESOLUTION
    assert card["lineage"] is None
    assert [d["role"] for d in card["datasets"]].count("val") == 1
    assert {d["sha256"] for d in card["datasets"]} == {run_digest(run) for run in runs[:4]}
    assert len(card["learning_curve"]["loss"]) == 3 and None not in card["learning_curve"]["val_rmse"]
    assert card["training"]["batch_size"] == 128 and card["training"]["samples"]["val"] > 0
    assert card["metrics"]["val"]["n"] == card["training"]["samples"]["val"]
    assert card["frameworks"]["torch"] == torch.__version__


@pytest.mark.training  # trains an adapter (about 6 s)
def test_frozen_layers_do_not_change_and_the_adapter_trains(runs):
    samples = extract_samples(runs[:2], channels=["elevation", "a", "b"], window=8, cost="velocity")
    torch.manual_seed(0)
    net = CostNet(feature_channels(["elevation"]), adapter_from=samples.channels)
    before = {name: tensor.clone() for name, tensor in net.state_dict().items()}
    fit(net, samples, None, epochs=2, seed=0, frozen_layers=4)
    after = net.state_dict()
    for name in ("body.conv1.weight", "body.bn1.running_mean", "body.bn1.running_var", "body.prelu1.weight"):
        assert torch.equal(before[name], after[name]), name
    for name in ("adapter.weight", "body.conv2.weight", "body.bn2.running_mean", "body.dense2.weight"):
        assert not torch.equal(before[name], after[name]), name


def test_fit_refuses_samples_of_other_channels(runs):
    samples = extract_samples(runs[:1], channels=["elevation", "a", "b"], window=8, cost="velocity")
    with pytest.raises(TerrexError, match="feature channels"):
        fit(CostNet(feature_channels(["elevation"])), samples, None, epochs=1)


def test_bad_training_requests_are_clear_errors(runs):
    with pytest.raises(TerrexError, match="unknown training option"):
        costmodel.train(runs[:2], robot="scarab2", cost="velocity", epochs=1, learning_rate=0.1)
    with pytest.raises(TerrexError, match="not 'spot'"):
        costmodel.train(runs[:2], robot="spot", cost="velocity", epochs=1)
    with pytest.raises(TerrexError, match="no cost 'angle'"):
        costmodel.train(runs[:2], robot="scarab2", cost="angle", epochs=1)
    with pytest.raises(TerrexError, match="epochs"):
        costmodel.train(runs[:2], robot="scarab2", cost="velocity", epochs=0)


def test_huber_loss_is_squared_near_the_cost_and_linear_for_outliers():
    from costmodel.learn.fit import _loss
    from costmodel.learn.recipe import HUBER_DELTA

    target = torch.tensor([2.0, 2.0])
    near, far = torch.tensor([2.0 + HUBER_DELTA / 2, 2.0]), torch.tensor([2.0, 2.0 + 4 * HUBER_DELTA])
    assert float(_loss(near, target, "huber", 1.0)) == pytest.approx((HUBER_DELTA / 2) ** 2 / 2 / 2)
    # an outlier of 4 δ weighs δ (4 δ − δ/2) — linear — where the squared error would give 16 δ²
    assert float(_loss(far, target, "huber", 1.0)) == pytest.approx(HUBER_DELTA * 3.5 * HUBER_DELTA / 2)
    assert float(_loss(far, target, "mse", 1.0)) == pytest.approx(16 * HUBER_DELTA ** 2 / 2)


def test_learning_curve_png(short_training, tmp_path):
    import matplotlib.image

    path = plot_learning_curve(short_training.card["learning_curve"], tmp_path / "curve.png")
    image = matplotlib.image.imread(path)
    assert image.shape[0] > 200 and image.shape[1] > 400
    assert image.std() > 0.01


def test_one_place_holds_every_default_of_the_recipe():
    assert TRAIN_OPTIONS == {k: v for k, v in vars(DEFAULT_RECIPE).items() if k != "epochs"}
    assert DEFAULT_RECIPE.patience and DEFAULT_RECIPE.fallback and DEFAULT_RECIPE.augmentation == "auto"
    assert (THESIS_RECIPE.patience, THESIS_RECIPE.weight_decay, THESIS_RECIPE.augmentation,
            THESIS_RECIPE.fallback, THESIS_RECIPE.loss) == (None, 0.0, None, None, "mape")
    with pytest.raises(dataclasses.FrozenInstanceError):
        DEFAULT_RECIPE.lr = 1.0      # frozen: one recipe object, never changed in place


def test_validation_holds_out_whole_terrains(runs):
    # two runs on each of four maps: a terrain (its map) is either all training or all validation
    twins = [run for run in runs[:4] for _ in range(2)]
    assert len({terrain_of(run) for run in twins}) == 4
    train_runs, val_runs, how = validation_split(twins, 0.25, seed=1)
    assert how == "1 of 4 terrains" and len(val_runs) == 2
    assert not {terrain_of(r) for r in train_runs} & {terrain_of(r) for r in val_runs}
    # runs of one terrain are split by run; sources name simulated and public terrains
    same = [runs[0]] * 4
    assert validation_split(same, 0.25, seed=1)[2] == "1 of 4 runs of one terrain"
    assert terrain_of(Run("scarab2", "hall", "sim:seed=3;terrain_seed=77;areas=hall;size_m=12", runs[0].map,
                          runs[0].trajectory, runs[0].costs)) == "sim:77"
    assert terrain_of(Run("pioneer3at", "bars1", "chavez2018/bars1_training_3.csv", runs[0].map,
                          runs[0].trajectory, runs[0].costs)) == "chavez2018:bars1"


@pytest.mark.parametrize("element", GROUPS["dihedral"])
def test_window_symmetries_are_exact_on_corner_features(element):
    """Features of the mirrored or rotated cells equal the transformed features of the cells."""
    transpose, flip_x, flip_y = element
    rng = np.random.default_rng(0)
    cells = rng.normal(size=(4, 3, 8, 8)).astype(np.float32)
    channels = ["elevation", "a", "b"]
    moved = np.swapaxes(cells, 2, 3) if transpose else cells
    moved = moved[..., ::-1] if flip_x else moved
    moved = moved[..., ::-1, :] if flip_y else moved
    expected = compute_features(np.ascontiguousarray(moved), channels, RESOLUTION)
    got = transform(torch.from_numpy(compute_features(cells, channels, RESOLUTION)), feature_channels(channels),
                    transpose, flip_x, flip_y)
    np.testing.assert_allclose(got.numpy(), expected, rtol=1e-5, atol=1e-5)


def test_unlearnable_cost_falls_back_to_the_constant(runs):
    noisy = []
    for k, run in enumerate(runs[:6]):
        cost = 2.0 + np.random.default_rng(k).exponential(1.0, len(run.trajectory))
        noisy.append(Run(run.robot, run.area, run.source, run.map, run.trajectory, {"velocity": cost}))
    # 15 epochs: the network over-fits the noise as after 30 (validation RMSE 0.9583 against the
    # constant's 0.9553; 0.9588 after 30), at half the CPU (round 15)
    model = costmodel.train(noisy[:4], robot="scarab2", cost="velocity", epochs=15, seed=0, val_runs=noisy[4:],
                            lr=1e-2, patience=None, weight_decay=0.0, augmentation=None, fallback="constant",
                            architecture_id=ARCHITECTURE_ID)
    fallback = model.card["training"]["fallback"]
    assert fallback["used"] and fallback["val_rmse_network"] >= fallback["val_rmse_constant"]
    costs = model.costmap(runs[0].map)
    level = np.mean(extract_samples(noisy[:4], channels=["elevation", "a", "b"], window=8, cost="velocity").costs)
    assert np.nanmax(np.abs(costs - level)) < 1e-4 * level and np.isfinite(costs).sum() > 0
    # off, the over-fitted network is kept
    kept = costmodel.train(noisy[:4], robot="scarab2", cost="velocity", epochs=15, seed=0, val_runs=noisy[4:],
                           lr=1e-2, patience=None, weight_decay=0.0, augmentation=None, fallback=None,
                           architecture_id=ARCHITECTURE_ID)
    assert not kept.card["training"]["fallback"]["used"] and np.nanstd(kept.costmap(runs[0].map)) > 0.01


def test_early_stopping_ends_training_and_the_thesis_recipe_runs_every_epoch(runs):
    noisy = [Run(r.robot, r.area, r.source, r.map, r.trajectory,
                 {"velocity": 2.0 + np.random.default_rng(k).exponential(1.0, len(r.trajectory))})
             for k, r in enumerate(runs[:4])]
    # the default recipe's learning rate: its best epoch is the 10th, stopped at the 15th (with
    # lr=1e-2 until round 15: the 31st and 36th, twice the CPU)
    stopped = costmodel.train(noisy[:3], robot="scarab2", cost="velocity", epochs=200, seed=0, val_runs=noisy[3:],
                              patience=5)
    training = stopped.card["training"]
    assert training["epochs_run"] < 200 and training["epochs_run"] - training["best_epoch"] == 5
    thesis = costmodel.train(noisy[:3], robot="scarab2", cost="velocity", epochs=8, seed=0, val_runs=noisy[3:],
                             **{k: v for k, v in THESIS_RECIPE.options().items() if k not in ("window", "name")})
    assert thesis.card["training"]["epochs_run"] == 8 and thesis.card["training"]["augmentation"] is None
    assert stopped.card["training"]["augmentation"] == "dihedral" and stopped.card["training"]["weight_decay"] > 0


def test_shrinkage_toward_the_constant_is_chosen_on_validation_and_folded_into_the_network(runs):
    noisy = [Run(r.robot, r.area, r.source, r.map, r.trajectory,
                 {"velocity": r.cost("velocity") + np.random.default_rng(k).exponential(1.5, len(r.trajectory))})
             for k, r in enumerate(runs[:6])]
    model = costmodel.train(noisy[:4], robot="scarab2", cost="velocity", epochs=20, seed=0, val_runs=noisy[4:],
                            lr=1e-2, patience=None, fallback="shrink", architecture_id=ARCHITECTURE_ID)
    record = model.card["training"]["fallback"]
    assert record["rule"] == "shrink" and 0.0 <= record["alpha"] <= 1.0
    # the grid holds α = 0 (the constant) and 1 (the network): the kept model is at least as good as both
    assert record["val_rmse_kept"] <= min(record["val_rmse_network"], record["val_rmse_constant"]) + 1e-6
    assert costmodel.evaluate(model, noisy[4:])["rmse"] == pytest.approx(record["val_rmse_kept"], rel=1e-5)
    # folded into the output layer: the costmap is still the windows' own scores
    terrain = runs[6].map
    rows, cols = (grid.ravel() for grid in np.indices(terrain.shape))
    reference = model.score_cells(terrain, rows, cols).reshape(terrain.shape)
    np.testing.assert_allclose(model.costmap(terrain), reference, rtol=1e-4)
