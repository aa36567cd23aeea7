"""Robot-frame windows and oriented costmaps: exactness, rotation conventions, selection, cards."""

from __future__ import annotations

import json
import math

import numpy as np
import pytest
import torch
from tests.testkit.dense import RESOLUTION, every_cell, random_map
from tests.testkit.synthetic import synthetic_run

from costmodel.core.budget import BudgetError, max_cells, set_max_cells
from costmodel.core.errors import ModelError
from costmodel.model.features import compute_features, feature_channels
from costmodel.model.cost_model import CostModel
from costmodel.model.loading import load_model
from costmodel.model.network import CostNet
from costmodel.model.oriented import bin_heading, heading_windows
from costmodel.core.robots import RobotProfile
from costmodel.model.samples import extract_samples
from costmodel.core.terrain_map import TerrainMap
from costmodel.learn.evaluation import evaluate
from costmodel.learn.training import train
from tests.testkit.oriented import oriented_model



def uphill_network() -> CostNet:
    """A hand-set network whose log-cost is the window's mean ``elevation.dx`` (slope along the
    window's columns): costly uphill ahead, cheap downhill."""
    network = CostNet(feature_channels(["elevation"]))
    with torch.no_grad():
        for parameter in network.parameters():
            parameter.zero_()
        body = network.body
        body.bn1.weight.fill_(1.0)
        body.bn2.weight.fill_(1.0)
        for prelu in (body.prelu1, body.prelu2, body.prelu3):
            prelu.weight.fill_(1.0)                  # identity
        body.conv1.weight[0, 0] = 1.0 / 9.0           # mean dx over 3 × 3 corners
        body.conv2.weight[0, 0] = 1.0 / 4.0
        body.dense1.weight[0, 0] = 1.0
        body.dense2.weight[0, 0] = 1.0
    return network.eval()


def assert_dense_equals_reference(model: CostModel, terrain: TerrainMap, headings: int) -> float:
    stack = model.costmap(terrain, heading="all")
    assert stack.shape == (headings, *terrain.shape) and stack.dtype == np.float32
    rows, cols = every_cell(terrain)
    worst = 0.0
    for k in range(headings):
        reference = model.score_cells(terrain, rows, cols, yaw=bin_heading(k, headings)).reshape(terrain.shape)
        np.testing.assert_array_equal(np.isnan(stack[k]), np.isnan(reference), err_msg=f"bin {k}")
        scored = ~np.isnan(reference)
        assert scored.sum() > 0.3 * reference.size
        worst = max(worst, float(np.max(np.abs(stack[k][scored] - reference[scored]) / reference[scored])))
    assert worst <= 1e-4
    return worst


@pytest.mark.parametrize("channels, window, shape, ahead, headings", [
    (["elevation", "a", "b"], 8, (41, 37), 0, 16),
    pytest.param(["elevation"], 16, (45, 52), 3, 6, marks=pytest.mark.slow),  # slow: the widest window's 2340 cells × 6 headings one by one (0.7 s of CPU)
    (["elevation", "a"], 8, (30, 33), 2, 4),
    (["elevation"], 7, (26, 29), 0, 5),
])
def test_oriented_costmap_equals_scoring_each_rotated_window_alone(channels, window, shape, ahead, headings):
    model = oriented_model(channels, window, ahead=ahead, headings=headings)
    assert_dense_equals_reference(model, random_map(shape, channels), headings)


@pytest.mark.slow  # every cell's rotated windows scored one by one against the dense costmap (about 0.7 s of CPU)
def test_oriented_costmap_is_exact_far_from_the_frame_origin_and_across_band_seams(monkeypatch):
    import costmodel.model.dense

    monkeypatch.setattr(costmodel.model.dense, "BAND", 16)     # many bands, so their seams are tested
    model = oriented_model(["elevation"], 8, headings=8)
    base = random_map((60, 70), ["elevation"])
    terrain = TerrainMap(base.layers, RESOLUTION, origin_x=512_345.6, origin_y=5_412_345.1)   # UTM-like
    assert_dense_equals_reference(model, terrain, 8)


def test_ramp_along_x_gives_the_slope_ahead_uphill_at_heading_0_and_mirrored_at_pi():
    slope = 0.3
    x = (np.arange(40) + 0.5) * RESOLUTION
    terrain = TerrainMap({"elevation": np.tile(slope * x, (40, 1)).astype(np.float32)}, RESOLUTION)
    rows, cols = np.array([20]), np.array([20])
    for heading in [bin_heading(k, 16) for k in range(16)] + [0.3, 2.1, -1.7]:
        windows, outside = heading_windows(terrain.stack(["elevation"]), terrain, rows, cols, heading, 8)
        assert not outside.any()
        dx, dy, dxy = compute_features(windows, ["elevation"], RESOLUTION)[0]
        # bilinear interpolation is exact on planes: the slope along and across the heading
        np.testing.assert_allclose(dx, slope * math.cos(heading), atol=1e-4)
        np.testing.assert_allclose(dy, -slope * math.sin(heading), atol=1e-4)
        np.testing.assert_allclose(dxy, 0.0, atol=1e-4)
    model = oriented_model(["elevation"], 8, headings=16, network=uphill_network())
    costs = model.costmap(terrain, heading="all")[:, 20, 20]
    assert np.argmax(costs) == 0 and np.argmin(costs) == 8          # uphill ahead at 0, downhill at π
    np.testing.assert_allclose(costs[4], costs[12], rtol=1e-6)      # side-on either way: the same
    assert costs[0] > costs[4] > costs[8]
    raw = [model.network.architecture.raw_log_cost(float(cost)) for cost in costs[[0, 8]]]
    np.testing.assert_allclose(raw, [slope, -slope], atol=1e-3)      # log-cost: the mean slope ahead


def test_a_step_seen_head_on_is_a_slope_along_the_heading_and_side_on_a_slope_across_it():
    elevation = np.zeros((40, 40), dtype=np.float32)
    elevation[:, 21:] = 0.2                                         # a 0.2 m step up at x between cols 20 and 21
    terrain = TerrainMap({"elevation": elevation}, RESOLUTION)
    cells = terrain.stack(["elevation"])
    rows, cols = np.array([20]), np.array([20])
    features = {}
    for k in range(4):
        windows, _ = heading_windows(cells, terrain, rows, cols, bin_heading(k, 4), 8)
        features[k] = compute_features(windows, ["elevation"], RESOLUTION)[0]
    step = 0.2 / RESOLUTION                                          # dx of a corner on the edge
    assert features[0][0].max() == pytest.approx(step) and np.abs(features[0][1]).max() == 0
    assert features[2][0].min() == pytest.approx(-step) and np.abs(features[2][1]).max() == 0
    for k in (1, 3):                                                # side-on: the step runs along the heading
        assert np.abs(features[k][0]).max() == 0
        assert np.abs(features[k][1]).max() == pytest.approx(step)
    assert features[1][1].min() == pytest.approx(-step)             # heading +y: the step rises to the right
    model = oriented_model(["elevation"], 8, headings=4, network=uphill_network())
    costs = model.costmap(terrain, heading="all")[:, 20, 20]
    assert costs[1] == pytest.approx(costs[3])
    assert costs[0] > costs[1] > costs[2]


def test_axis_aligned_headings_in_the_robot_frame_equal_map_frame_windows():
    channels = ["elevation", "a", "b"]
    robot = oriented_model(channels, 8, headings=4)
    flat = oriented_model(channels, 8, frame="map", network=robot.network)
    terrain = random_map((33, 29), channels)
    np.testing.assert_array_equal(robot.costmap(terrain, heading=0), flat.costmap(terrain))
    # heading π/2: the map turned a quarter (rotated columns run along +y, rows along -x)
    turned = TerrainMap({name: np.ascontiguousarray(np.rot90(layer)) for name, layer in terrain.layers.items()},
                        RESOLUTION)
    quarter, turned_flat = robot.costmap(terrain, heading=1), flat.costmap(turned)
    rows, cols = every_cell(terrain)
    np.testing.assert_allclose(quarter[rows, cols], turned_flat[terrain.shape[1] - 1 - cols, rows], rtol=1e-6)


def test_crops_of_a_map_give_the_same_rotated_windows():
    model = oriented_model(["elevation"], 8, headings=8)
    terrain = random_map((50, 50), ["elevation"])
    crop = TerrainMap({"elevation": terrain.layer("elevation")[7:45, 5:41]}, RESOLUTION,
                      origin_x=terrain.origin_x + 5 * RESOLUTION, origin_y=terrain.origin_y + 7 * RESOLUTION)
    whole, part = model.costmap(terrain, heading="all")[:, 7:45, 5:41], model.costmap(crop, heading="all")
    inner = np.isfinite(part)
    assert inner.sum() > 0.4 * part.size
    np.testing.assert_allclose(part[inner], whole[inner], rtol=1e-5)


def test_training_samples_at_a_pose_yaw_are_the_windows_scoring_uses():
    run = synthetic_run(3, size=48, poses=200)
    model = oriented_model(["elevation", "a", "b"], 8, ahead=2, headings=16)
    samples = extract_samples([run], channels=model.channels, window=8, cost="velocity", frame="robot", ahead=2)
    rows, cols = run.pose_cells()
    windows, outside = heading_windows(run.map.stack(model.channels), run.map, rows, cols, run.trajectory.yaw, 8, 2)
    kept = ~outside.any(axis=(1, 2))
    assert samples.dropped == {"off_map": int((~kept).sum()), "unknown": 0, "bad_cost": 0} and kept.sum() > 100
    np.testing.assert_array_equal(samples.features,
                                  compute_features(windows[kept], model.channels, RESOLUTION))
    # the model on a sample == score_cells at the pose's yaw == the oriented costmap where yaw is a bin's heading
    np.testing.assert_allclose(model.predict(samples.features),
                               model.score_cells(run.map, rows[kept], cols[kept], yaw=run.trajectory.yaw[kept]),
                               rtol=1e-6)
    run.trajectory.yaw[:] = bin_heading(3, 16)                        # every pose heading along bin 3
    samples = extract_samples([run], channels=model.channels, window=8, cost="velocity", frame="robot", ahead=2)
    _, outside = heading_windows(run.map.stack(model.channels), run.map, rows, cols, bin_heading(3, 16), 8, 2)
    kept = ~outside.any(axis=(1, 2))
    np.testing.assert_allclose(model.predict(samples.features), model.costmap(run.map, heading=3)[rows[kept], cols[kept]],
                               rtol=1e-5)


def test_average_cells_in_the_robot_frame_groups_by_cell_and_heading():
    run = synthetic_run(4, size=48, poses=300)
    per_pose = extract_samples([run], channels=["elevation"], window=8, cost="velocity", frame="robot")
    averaged = extract_samples([run], channels=["elevation"], window=8, cost="velocity", frame="robot",
                               average_cells=True)
    assert 0 < len(averaged) < len(per_pose)
    assert averaged.costs.mean() == pytest.approx(per_pose.costs.mean(), rel=0.2)


@pytest.mark.slow  # oriented costmaps at several thread counts (about 2 s)
def test_oriented_costmaps_are_deterministic_and_do_not_depend_on_the_thread_count():
    model = oriented_model(["elevation", "a", "b"], 8, headings=8)
    terrain = random_map((300, 280), ["elevation", "a", "b"])
    before = torch.get_num_threads()
    try:
        torch.set_num_threads(2)
        two = model.costmap(terrain, heading="all")
        torch.set_num_threads(1)
        one = model.costmap(terrain, heading="all")
    finally:
        torch.set_num_threads(before)
    np.testing.assert_array_equal(two, one)
    np.testing.assert_array_equal(model.costmap(terrain, heading="all"), one)


def test_heading_selection():
    model = oriented_model(["elevation"], 8, headings=8)
    terrain = random_map((40, 40), ["elevation"])
    stack = model.costmap(terrain, heading="all")
    expected = np.where(np.isnan(stack).all(axis=0), np.nan, np.nanmin(np.where(np.isnan(stack), np.inf, stack), axis=0))
    np.testing.assert_array_equal(model.costmap(terrain), expected)          # "min" is the default
    np.testing.assert_array_equal(model.costmap(terrain, heading=np.int64(5)), stack[5])
    assert np.isnan(stack).any(axis=0).sum() > np.isnan(expected).sum()      # min skips NaN bins
    np.testing.assert_array_equal(model.costmap(terrain, heading="all", headings=4)[1], stack[2])
    for bad, message in (("max", "heading must be"), (8, "out of range"), (-1, "out of range"), (True, "heading must be"),
                         (2.0, "heading must be")):
        with pytest.raises(ModelError, match=message):
            model.costmap(terrain, heading=bad)
    with pytest.raises(ModelError, match="no sigma layer"):
        model.costmap(terrain, layer="sigma")
    with pytest.raises(ModelError, match="layer must be"):
        model.costmap(terrain, layer="median")
    with pytest.raises(ModelError, match="needs the yaw"):
        model.score_cells(terrain, np.array([20]), np.array([20]))


def test_a_map_frame_model_has_one_heading_bin():
    model = oriented_model(["elevation"], 8, frame="map")
    assert (model.window_frame, model.headings, model.window_ahead) == ("map", 1, 0)
    terrain = random_map((30, 30), ["elevation"])
    flat = model.costmap(terrain)
    np.testing.assert_array_equal(model.costmap(terrain, heading=0), flat)
    np.testing.assert_array_equal(model.costmap(terrain, heading="all"), flat[None])
    np.testing.assert_array_equal(model.score_cells(terrain, *every_cell(terrain), yaw=1.0),
                                  model.score_cells(terrain, *every_cell(terrain)))      # the yaw is ignored
    with pytest.raises(ModelError, match="unoriented model has the one bin 0"):
        model.costmap(terrain, heading=1)
    with pytest.raises(ModelError, match="one heading bin"):
        model.costmap(terrain, headings=4)


def test_all_headings_are_checked_against_the_output_budget():
    model = oriented_model(["elevation"], 8, headings=16)
    terrain = random_map((40, 40), ["elevation"])
    before = max_cells()
    set_max_cells(40 * 40)
    try:
        with pytest.raises(BudgetError, match="costmap of 16 headings"):
            model.costmap(terrain, heading="all")
        assert model.costmap(terrain).shape == (40, 40)                # min streams: never K maps at once
    finally:
        set_max_cells(before)


def test_the_card_records_the_window_frame_and_k(tmp_path):
    model = oriented_model(["elevation"], 8, ahead=2, headings=12)
    card = json.loads((model.save(tmp_path / "m") / "card.json").read_text())
    assert (card["window_frame"], card["window_ahead"], card["headings"]) == ("robot", 2, 12)
    loaded = load_model(tmp_path / "m")
    assert (loaded.window_frame, loaded.window_ahead, loaded.headings) == ("robot", 2, 12)
    old = {key: value for key, value in card.items() if key not in ("window_frame", "window_ahead", "headings")}
    older = CostModel(model.network, old)                            # cards from before: map frame, K = 1
    assert (older.window_frame, older.window_ahead, older.headings) == ("map", 0, 1)
    for changes, message in (({"window_frame": "body"}, "window frame must be"),
                             ({"headings": 0}, "headings must be an integer"),
                             ({"headings": True}, "headings must be an integer"),
                             ({"window_ahead": 9}, "window_ahead must be in"),
                             ({"window_frame": "map"}, "no heading to look ahead"),
                             ({"window_frame": "map", "window_ahead": 0}, "headings must be 1")):
        with pytest.raises(ModelError, match=message):
            CostModel(model.network, {**card, **changes})


def test_robot_profiles_give_the_window_in_metres_and_its_frame():
    profile = RobotProfile(name="rover", kind="wheeled", window_m=1.2, channels=("elevation",),
                           cost_methods=("velocity",), default_cost="velocity", footprint=(0.5, 0.47), mass=12.0,
                           window_frame="robot", window_ahead_m=0.3)
    assert (profile.window, profile.window_ahead) == (16, 4)
    assert profile.to_dict()["window"] == 16 and profile.to_dict()["window_frame"] == "robot"
    with pytest.raises(ModelError, match="window frame"):
        RobotProfile(name="rover", kind="wheeled", window_m=0.6, channels=("elevation",), cost_methods=("velocity",),
                     default_cost="velocity", footprint=(0.5, 0.47), mass=12.0, window_frame="world")
    with pytest.raises(ModelError, match="no heading"):
        RobotProfile(name="rover", kind="wheeled", window_m=0.6, channels=("elevation",), cost_methods=("velocity",),
                     default_cost="velocity", footprint=(0.5, 0.47), mass=12.0, window_ahead_m=0.15)


def test_training_a_robot_frame_model_end_to_end():
    runs = [synthetic_run(seed, size=48, poses=300) for seed in range(3)]
    model = train(runs[:2], robot="scarab2", cost="velocity", epochs=2, val_runs=runs[2:],
                  window_frame="robot", window_ahead=1)
    assert (model.window_frame, model.window_ahead, model.headings) == ("robot", 1, 16)
    assert model.card["training"]["samples"]["train"] > 0
    scores = evaluate(model, runs[2:])
    assert scores["n"] > 0 and math.isfinite(scores["rmse"])
    assert model.costmap(runs[2].map).shape == (48, 48)


@pytest.mark.skipif(not torch.cuda.is_available(), reason="no CUDA GPU here")
def test_gpu_oriented_costmap_equals_the_reference():
    model = oriented_model(["elevation", "a", "b"], 8, headings=4)
    terrain = random_map((70, 90), ["elevation", "a", "b"])
    stack = model.costmap(terrain, heading="all", device="cuda")
    rows, cols = every_cell(terrain)
    for k in range(4):
        reference = model.score_cells(terrain, rows, cols, yaw=bin_heading(k, 4)).reshape(terrain.shape)
        scored = np.isfinite(reference)
        np.testing.assert_array_equal(np.isfinite(stack[k]), scored)
        assert np.max(np.abs(stack[k][scored] - reference[scored]) / reference[scored]) <= 1e-4


@pytest.mark.slow  # several oriented costmaps through the CLI (about 1.5 s)
def test_cli_costmap_selects_headings_and_records_k(tmp_path, capsys):
    from app.cli.main import main
    from costmodel.io.h5files import write_run

    run_file = write_run(tmp_path / "run.h5", synthetic_run(5, size=40, poses=200))
    model = oriented_model(["elevation", "a", "b"], 8, headings=8)
    model.save(tmp_path / "model")
    out, png = tmp_path / "cost.npy", tmp_path / "cost.png"
    base = ["costmap", "--model", str(tmp_path / "model"), "--map", str(run_file), "--out", str(out)]
    assert main(base + ["--heading", "all", "--png", str(png)]) == 0
    summary = json.loads(capsys.readouterr().out)
    stack = np.load(out)
    assert stack.shape == (8, 40, 40) and summary["headings"] == 8 and summary["heading"] == "all"
    assert png.stat().st_size > 10_000
    assert main(base + ["--heading", "3"]) == 0
    assert json.loads(capsys.readouterr().out)["heading"] == 3
    np.testing.assert_array_equal(np.load(out), stack[3])
    assert main(base + ["--png", str(png)]) == 0
    assert json.loads(capsys.readouterr().out)["shape"] == [40, 40]
    for extra, message in ((["--heading", "9"], "out of range"), (["--heading", "north"], "heading must be"),
                           (["--layer", "sigma"], "no sigma layer")):
        assert main(base + extra) == 1
        assert message in capsys.readouterr().err
