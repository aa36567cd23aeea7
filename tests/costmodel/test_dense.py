"""Whole-map costmaps equal per-window scoring, borders, unknown cells and tiles included."""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
import torch

import costmodel.model.dense
from costmodel.model.dense import DenseScorer, tile_grid
from costmodel.core.errors import ModelError
from costmodel.model.features import compute_features, feature_channels
from costmodel.model.fourier import FourierArchitecture, FourierNet
from costmodel.model.cost_model import CostModel
from costmodel.model.network import CostNet
from costmodel.model.samples import max_unknown_cells
from costmodel.core.terrain_map import TerrainMap
from tests.testkit.dense import RESOLUTION, every_cell, random_map, random_model, randomise_statistics


def assert_equal_to_reference(model: CostModel, terrain: TerrainMap, costmap: np.ndarray) -> None:
    reference = model.score_cells(terrain, *every_cell(terrain)).reshape(terrain.shape)
    np.testing.assert_array_equal(np.isnan(costmap), np.isnan(reference))
    scored = ~np.isnan(reference)
    assert scored.any()
    relative = np.abs(costmap[scored] - reference[scored]) / np.abs(reference[scored])
    assert relative.max() <= 1e-4


@pytest.mark.parametrize("channels, window, shape", [(["elevation", "a", "b"], 8, (41, 37)),
                                                     (["elevation"], 16, (45, 52)),
                                                     (["elevation", "a"], 7, (20, 23)),
                                                     (["elevation"], 6, (12, 9))])
def test_costmap_equals_scoring_each_window_alone_on_every_cell(channels, window, shape):
    model = random_model(channels, window)
    terrain = random_map(shape, channels)
    costmap = model.costmap(terrain)
    assert costmap.shape == shape and costmap.dtype == np.float32
    assert_equal_to_reference(model, terrain, costmap)
    # border band: cells whose window leaves the map are NaN, the next ones are scored
    low, high = window // 2, window - 1 - window // 2
    assert np.isnan(costmap[:low]).all() and np.isnan(costmap[:, :low]).all()
    assert np.isnan(costmap[shape[0] - high:]).all() and np.isnan(costmap[:, shape[1] - high:]).all()
    inner = costmap[low:shape[0] - high, low:shape[1] - high]
    assert np.isfinite(inner[:, 0]).any() and np.isfinite(inner[0]).any()
    assert np.isfinite(inner[:, -1]).any() and np.isfinite(inner[-1]).any()


def test_costmap_with_an_adapter_folded_in_equals_the_reference():
    model = random_model(["elevation"], 8, adapter_from=["elevation", "a", "b"])
    terrain = random_map((30, 33), ["elevation", "a", "b"])
    assert_equal_to_reference(model, terrain, model.costmap(terrain))


def test_windows_with_more_unknown_cells_than_allowed_are_nan():
    window, fraction = 8, 0.1
    limit = max_unknown_cells(window, fraction)           # 6 of 64 cells
    model = random_model(["elevation"], window, max_unknown_fraction=fraction)
    base = random_map((30, 30), ["elevation"], holes=False)
    for unknown, expect_nan in ((limit, False), (limit + 1, True)):
        elevation = base.layer("elevation").copy()
        # put the unknown cells inside the window of cell (15, 15): rows 11..18, cols 11..18
        for r, c in [(11 + k // 4, 11 + k % 4) for k in range(unknown)]:
            elevation[r, c] = np.nan
        terrain = TerrainMap({"elevation": elevation}, RESOLUTION)
        costmap = model.costmap(terrain)
        assert np.isnan(costmap[15, 15]) == expect_nan
        assert np.isnan(model.score_cells(terrain, np.array([15]), np.array([15]))[0]) == expect_nan
        assert_equal_to_reference(model, terrain, costmap)


def test_unknown_cells_in_accepted_windows_are_filled_the_same_way_in_both_paths():
    model = random_model(["elevation", "a", "b"], 8)
    terrain = random_map((26, 26), ["elevation", "a", "b"], holes=False)
    terrain.layers["a"][12, 12] = np.nan
    costmap = model.costmap(terrain)
    assert np.isfinite(costmap[12, 12])
    assert_equal_to_reference(model, terrain, costmap)


@pytest.mark.parametrize("tile", [3, 7, 13])
def test_tiles_join_without_seams(tile):
    model = random_model(["elevation", "a", "b"], 8, seed=3)
    terrain = random_map((47, 39), ["elevation", "a", "b"], seed=3)
    features = compute_features(terrain.stack(model.channels), model.channels, RESOLUTION)
    whole = DenseScorer(model.network, 8, tile=1024).raw_log_costs(features)
    tiled = DenseScorer(model.network, 8, tile=tile).raw_log_costs(features)
    assert whole.shape == (40, 32)
    np.testing.assert_allclose(tiled, whole, rtol=0, atol=1e-5)


@pytest.mark.parametrize("threads", [1, 2, 3])
def test_costmap_tiles_cut_from_the_cells_join_without_seams(monkeypatch, threads):
    # each CPU tile computes its own block's features and unknown-cell counts: small tiles put
    # seams through the hole, the single unknown cells and the borders
    model = random_model(["elevation", "a", "b"], 8, seed=3)
    terrain = random_map((47, 39), ["elevation", "a", "b"], seed=3)
    whole = model.costmap(terrain)
    monkeypatch.setattr(costmodel.model.dense, "DEFAULT_TILE", 7)
    previous = torch.get_num_threads()
    torch.set_num_threads(threads)
    try:
        tiled = model.costmap(terrain)
    finally:
        torch.set_num_threads(previous)
    np.testing.assert_array_equal(np.isnan(tiled), np.isnan(whole))
    np.testing.assert_allclose(tiled, whole, rtol=1e-6, atol=0)
    assert_equal_to_reference(model, terrain, tiled)


@pytest.mark.parametrize("rows, cols, tile, workers, count", [(505, 505, 192, 2, 12), (1017, 1017, 192, 2, 36),
                                                              (505, 505, 192, 1, 9), (100, 90, 192, 2, 1),
                                                              (40, 32, 7, 3, 30), (3, 1, 1, 2, 3)])
def test_tile_grid_covers_every_position_once_in_even_tiles(rows, cols, tile, workers, count):
    tiles = tile_grid(rows, cols, tile, workers)
    assert len(tiles) == count
    covered = np.zeros((rows, cols), dtype=int)
    for r, c, h, w in tiles:
        covered[r:r + h, c:c + w] += 1
        assert 1 <= h <= tile and 1 <= w <= tile
    assert (covered == 1).all()
    heights, widths = {h for _, _, h, _ in tiles}, {w for _, _, _, w in tiles}
    assert max(heights) - min(heights) <= 1 and max(widths) - min(widths) <= 1


def test_tiles_of_a_fourier_network_join_without_seams():
    torch.manual_seed(6)
    features = feature_channels(["elevation", "a"])
    net = FourierNet(features, FourierArchitecture(harmonics=1, reach=2))
    randomise_statistics(net)
    corners = np.random.default_rng(6).normal(size=(len(features), 47, 39)).astype(np.float32)
    whole = DenseScorer(net, 12, tile=1024).outputs(corners)
    tiled = DenseScorer(net, 12, tile=9).outputs(corners)
    assert whole.shape == (3, 37, 29)
    np.testing.assert_allclose(tiled, whole, rtol=0, atol=1e-5)


def test_tiles_without_a_needed_position_are_skipped_and_the_rest_is_unchanged():
    model = random_model(["elevation"], 8, seed=4)
    terrain = random_map((60, 50), ["elevation"], seed=4)
    features = compute_features(terrain.stack(model.channels), model.channels, RESOLUTION)
    scorer = DenseScorer(model.network, 8, tile=16)
    whole = scorer.raw_log_costs(features)
    needed = np.zeros(whole.shape, dtype=bool)
    needed[20, 30] = needed[50, 2] = True
    part = scorer.raw_log_costs(features, needed=needed, parallel=False)
    kept = np.isfinite(part)
    assert whole.shape == (53, 43)
    assert kept.sum() == 16 * 16 + 5 * 16              # the two tiles holding them (one cut by the edge)
    np.testing.assert_allclose(part[kept], whole[kept], rtol=0, atol=1e-5)
    assert kept[16:32, 16:32].all() and kept[48:, 0:16].all()


def test_maps_smaller_than_the_window_are_all_nan():
    model = random_model(["elevation"], 16)
    terrain = random_map((15, 40), ["elevation"], holes=False)
    assert np.isnan(model.costmap(terrain)).all()
    assert np.isnan(model.score_cells(terrain, np.array([7]), np.array([20]))).all()


def test_costmap_does_not_change_when_all_elevations_rise():
    model = random_model(["elevation", "a", "b"], 8)
    terrain = random_map((30, 30), ["elevation", "a", "b"], holes=False)
    raised = TerrainMap({name: layer + (10.0 if name == "elevation" else 0.0) for name, layer in terrain.layers.items()},
                        RESOLUTION)
    np.testing.assert_allclose(model.costmap(raised), model.costmap(terrain), rtol=2e-3)


@pytest.mark.parametrize("window, fourier", [(8, False), (16, False), (14, True)])
def test_fused_cpu_layers_equal_the_torch_layers(window, fourier):
    # a CPU tile of one runs the fused kernels (costmodel.model.dense_kernels), a batch of two
    # the torch layers: the same outputs, PReLU slopes of either sign and above 1 included
    torch.manual_seed(5)
    features = feature_channels(["elevation", "a"])
    net = FourierNet(features, FourierArchitecture(harmonics=1, reach=3)) if fourier else CostNet(features)
    randomise_statistics(net)
    with torch.no_grad():
        for name in ("prelu1", "prelu2", "prelu3"):
            getattr(net.body, name).weight.uniform_(-1.5, 1.5)
    scorer = DenseScorer(net, window)
    tile = torch.randn(1, len(features), 37, 29).contiguous(memory_format=torch.channels_last)
    with torch.inference_mode():
        fused = scorer._forward(tile)
        layered = scorer._forward(torch.cat([tile, tile]))[:1]
    assert fused.shape == layered.shape == (1, scorer.out_channels, 39 - window, 31 - window)
    np.testing.assert_allclose(fused.numpy(), layered.numpy(), rtol=1e-5, atol=1e-6)


# the check of the test below, in a process of its own: the suite may set OMP_NUM_THREADS=1,
# which hides what a fresh thread's default team would be
_OPENMP_TEAMS = """
import os, threading
import numpy as np, torch
from costmodel.model.torch_threads import map_single_threaded
rng = np.random.default_rng(0)
x = torch.from_numpy(rng.standard_normal((1, 150, 150, 5), dtype=np.float32)).permute(0, 3, 1, 2)  # channels-last
weight = torch.from_numpy(rng.standard_normal((32, 5, 3, 3), dtype=np.float32)).contiguous(memory_format=torch.channels_last)
both, lock, workers, seen = threading.Barrier(2, timeout=60), threading.Lock(), set(), set()
def task(_):
    both.wait()                                       # one task in each of the two workers
    with torch.inference_mode():
        torch.nn.functional.conv2d(x, weight, torch.zeros(32))
    with lock:
        workers.add(str(threading.get_native_id()))
        seen.update(os.listdir("/proc/self/task"))
torch.set_num_threads(2)
before = set(os.listdir("/proc/self/task"))           # torch's own pool included
map_single_threaded(task, [0, 1])
print(len(workers), len(seen - before - workers))
"""


@pytest.mark.skipif((os.cpu_count() or 1) < 2 or not Path("/proc/self/task").is_dir(),
                    reason="an OpenMP team needs two cores; threads are listed from Linux's /proc")
def test_parallel_tasks_run_their_convolutions_on_one_openmp_thread():
    # a fresh thread's oneDNN call on a channels-last tensor made from an array (conv1 of a
    # tile-sized map, a CPU tile's first op; for small maps oneDNN opens no team) took OpenMP's
    # default team of every core, one more spinning thread per worker, unless the worker set
    # its count first
    env = {name: value for name, value in os.environ.items() if name != "OMP_NUM_THREADS"}
    done = subprocess.run([sys.executable, "-c", _OPENMP_TEAMS], env=env, capture_output=True, text=True,
                          timeout=300, check=True)
    assert done.stdout.split() == ["2", "0"]          # two workers, no OpenMP thread of theirs


def test_flop_count_follows_the_layer_shapes():
    model = random_model(["elevation", "a", "b"], 8)
    scorer = DenseScorer(model.network, 8)
    macs = 9 * 5 * 32 + 4 * 32 * 64 + 64 * 32 + 32
    assert scorer.flops_per_position() == 2 * macs + 3 * 32 + 2 * 3 * 32


def test_an_unusable_device_is_a_clear_error():
    model = random_model(["elevation"], 8)
    terrain = random_map((20, 20), ["elevation"], holes=False)
    with pytest.raises(ModelError, match="unknown torch device"):
        model.costmap(terrain, device="warp-drive")
    if not torch.cuda.is_available():
        with pytest.raises(ModelError, match="no CUDA GPU"):
            model.costmap(terrain, device="cuda")
    np.testing.assert_array_equal(model.costmap(terrain, device="cpu"), model.costmap(terrain))


@pytest.mark.skipif(not torch.cuda.is_available(), reason="no CUDA GPU here")
def test_gpu_costmap_equals_the_reference():
    model = random_model(["elevation", "a", "b"], 8)
    terrain = random_map((70, 90), ["elevation", "a", "b"])
    assert_equal_to_reference(model, terrain, model.costmap(terrain, device="cuda"))
