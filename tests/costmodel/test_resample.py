"""costmodel.core.resample: the rules (max / mean / more than half unknown / nearest), costmaps at any
resolution, and training on runs at another resolution than the robot's."""

from __future__ import annotations

import numpy as np
import pytest
from tests.testkit.synthetic import synthetic_run

import costmodel
from costmodel.core.budget import BudgetError, max_cells, set_max_cells
from costmodel.core.resample import resample, resample_array, runs_at_resolution
from costmodel.model.costmaps import score
from costmodel.core.terrain_map import TerrainMap


def test_coarser_takes_max_elevation_mean_colour_and_half_unknown_rule():
    # 4 x 4 cells of 0.05 m → 2 x 2 cells of 0.1 m: each coarse cell holds 2 x 2 fine cells
    z = np.arange(16, dtype=np.float32).reshape(4, 4)
    a = z * 10
    z[0, 0] = np.nan                      # 1 of 4 unknown: still known
    z[2:4, 2] = np.nan                    # 2 of 4 unknown: "more than half" is not met, known
    a[0:2, 2:4] = [[np.nan, np.nan], [np.nan, 70.0]]   # 3 of 4 unknown: unknown
    out = resample(TerrainMap({"elevation": z, "a": a}, 0.05, 1.0, 2.0, "odom"), 0.1)
    assert out.shape == (2, 2) and out.resolution == 0.1
    assert (out.origin_x, out.origin_y, out.frame) == (1.0, 2.0, "odom")      # anchored at the map's origin
    np.testing.assert_array_equal(out.layer("elevation"), [[5, 7], [13, 15]])
    np.testing.assert_allclose(out.layer("a"), [[np.mean([0, 10, 40, 50]), np.nan],
                                                [np.mean([80, 90, 120, 130]), np.mean([100, 110, 140, 150])]])


def test_non_integer_ratio_assigns_each_fine_cell_by_its_centre():
    # 0.03 m → 0.075 m (ratio 2.5): fine centres at 0.015, 0.045 | 0.075 (on the edge: upper), 0.105, 0.135
    values = np.arange(5, dtype=np.float32)[None, :].repeat(5, axis=0)
    out = resample(TerrainMap({"elevation": values, "v": values}, 0.03), 0.075)
    assert out.shape == (2, 2)
    np.testing.assert_array_equal(out.layer("elevation")[0], [1, 4])
    np.testing.assert_allclose(out.layer("v")[0], [0.5, 3.0])


def test_cells_past_the_map_edge_count_as_unknown():
    # 3 fine cells of 0.05 → 2 coarse cells of 0.1; the second covers fine cell 2 and one past the edge
    values = np.ones((3, 3), dtype=np.float32)
    out = resample(TerrainMap({"elevation": values}, 0.05), 0.1)
    assert out.shape == (2, 2)
    # corner cell: 1 known of 4 → unknown; edge cells: 2 of 4 known → known
    np.testing.assert_array_equal(np.isnan(out.layer("elevation")), [[False, False], [False, True]])


def test_finer_takes_the_nearest_cell_and_same_resolution_is_a_copy():
    values = np.array([[1, 2], [3, np.nan]], dtype=np.float32)
    terrain = TerrainMap({"elevation": values}, 0.1, -1.0, 0.5)
    fine = resample(terrain, 0.025)
    assert fine.shape == (8, 8) and (fine.origin_x, fine.origin_y) == (-1.0, 0.5)
    expected = np.kron(values, np.ones((4, 4)))
    np.testing.assert_array_equal(fine.layer("elevation"), expected)
    same = resample(terrain, 0.1)
    np.testing.assert_array_equal(same.layer("elevation"), values)
    assert same.layers["elevation"] is not terrain.layers["elevation"]
    # round trip: coarsening the refined map gives the map back (max and mean of equal cells)
    np.testing.assert_array_equal(resample(fine, 0.1).layer("elevation"), values)


def test_leading_dimensions_and_errors():
    stack = np.stack([np.full((4, 4), k, dtype=np.float32) for k in range(3)])
    out = resample_array(stack, 0.05, 0.1, (2, 2), how="mean")
    assert out.shape == (3, 2, 2) and (out[2] == 2).all()
    with pytest.raises(costmodel.MapError, match="how="):
        resample_array(stack, 0.05, 0.1, (2, 2), how="median")
    with pytest.raises(costmodel.MapError, match="positive"):
        resample(TerrainMap({"elevation": stack[0]}, 0.05), -1)


def test_resampling_checks_the_cell_budget_before_allocating():
    before = max_cells()
    set_max_cells(10_000)
    try:
        with pytest.raises(BudgetError, match="resampled to 0.001 m"):
            resample(TerrainMap({"elevation": np.zeros((20, 20), np.float32)}, 0.1), 0.001)
    finally:
        set_max_cells(before)


@pytest.fixture(scope="module")
def model():
    runs = [synthetic_run(seed, size=40, poses=200) for seed in range(2)]
    return costmodel.train(runs, robot="scarab2", cost="velocity", epochs=1, seed=0, val_fraction=0.0)


def test_costmap_of_a_map_at_another_resolution(model):
    fine = synthetic_run(5, size=48).map
    fine = TerrainMap({name: np.kron(v, np.ones((2, 2))) for name, v in fine.layers.items()},
                      0.0375, 0.3, -0.2, "odom")                       # the same terrain at half the cell size
    with pytest.raises(costmodel.ModelError, match="resample"):
        model.costmap(fine)                                            # the model itself refuses it
    scored = score(model, fine)
    costs, grid = scored.mean, scored.grid
    assert grid.resolution == model.resolution and (grid.origin_x, grid.origin_y, grid.frame) == (0.3, -0.2, "odom")
    assert costs.shape == scored.shape == (48, 48) and scored.resampled_from == 0.0375 and not scored.on_map_grid
    np.testing.assert_array_equal(costs, model.costmap(resample(fine, model.resolution)))
    back = score(model, fine, resample_back=True)
    assert back.terrain is fine and back.mean.shape == fine.shape and back.on_map_grid
    np.testing.assert_array_equal(back.mean, np.kron(costs, np.ones((2, 2))))   # each fine cell: its coarse cell
    same = score(model, synthetic_run(5, size=48).map)
    assert same.grid.resolution == model.resolution and same.shape == (48, 48) and not same.resampled


def test_training_and_transfer_resample_runs_to_the_robots_grid(model):
    runs = [synthetic_run(seed, size=40, poses=200) for seed in range(2)]
    halved = [type(run)(robot=run.robot, area=run.area, source=run.source, trajectory=run.trajectory,
                        costs=run.costs, c_max=run.c_max,
                        map=TerrainMap({n: np.kron(v, np.ones((2, 2))) for n, v in run.map.layers.items()}, 0.0375))
              for run in runs]
    moved = runs_at_resolution(halved, 0.075)
    assert all(run.map.resolution == 0.075 and run.map.shape == (40, 40) for run in moved)
    assert runs_at_resolution(runs, 0.075)[0] is runs[0]                   # already on the grid: untouched
    trained = costmodel.train(halved, robot="scarab2", cost="velocity", epochs=1, seed=0, val_fraction=0.0)
    assert trained.resolution == 0.075 and trained.window == 8 + 2 * 3     # the heading-aware default's window
    student = costmodel.transfer(model, halved, robot="scarab2", cost="velocity", frozen=4, epochs=1, seed=0)
    assert student.resolution == 0.075
