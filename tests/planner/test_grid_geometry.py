"""One grid geometry (planner.geometry.GridGeometry) behind TerrainMap and the planner's world
conversion: the same cell centres, world → cell and round trip (SPEC §3)."""

from __future__ import annotations

import numpy as np
import pytest

import planner
from costmodel.core.terrain_map import TerrainMap
from planner import GridGeometry, PlanningError

# an odd resolution and an origin that is not a multiple of it, on both sides of zero
RESOLUTION, ORIGIN_X, ORIGIN_Y = 0.37, -3.71, 12.05
SHAPE = (7, 11)


@pytest.fixture
def terrain() -> TerrainMap:
    elevation = np.arange(SHAPE[0] * SHAPE[1], dtype=np.float32).reshape(SHAPE)
    return TerrainMap({"elevation": elevation}, RESOLUTION, ORIGIN_X, ORIGIN_Y, frame="odom")


def test_the_map_geometry_is_the_planners(terrain):
    assert terrain.geometry == GridGeometry(RESOLUTION, ORIGIN_X, ORIGIN_Y, "odom")
    assert terrain.geometry.extent(terrain.shape) == pytest.approx(
        (ORIGIN_X, ORIGIN_X + 11 * RESOLUTION, ORIGIN_Y, ORIGIN_Y + 7 * RESOLUTION))


def test_cell_centres_agree_with_the_convention(terrain):
    rows, cols = np.indices(SHAPE)
    x, y = terrain.cell_centers(rows, cols)
    gx, gy = terrain.geometry.cell_centers(rows, cols)
    assert np.array_equal(x, gx) and np.array_equal(y, gy)
    assert x == pytest.approx(ORIGIN_X + (cols + 0.5) * RESOLUTION)
    assert y == pytest.approx(ORIGIN_Y + (rows + 0.5) * RESOLUTION)   # rows grow with y
    points = np.stack([rows.ravel(), cols.ravel()], axis=1)
    assert np.array_equal(terrain.geometry.cell_points_to_world(points), np.stack([x.ravel(), y.ravel()], axis=1))


def test_world_to_cell_agrees_and_round_trips(terrain):
    geometry = terrain.geometry
    rows, cols = np.indices(SHAPE)
    back = terrain.world_to_cell(*terrain.cell_centers(rows, cols))
    assert np.array_equal(back[0], rows) and np.array_equal(back[1], cols)
    assert back[0].dtype == np.int64

    rng = np.random.default_rng(12)
    left, right, bottom, top = geometry.extent(SHAPE)
    x = rng.uniform(left - 1.0, right + 1.0, 500)
    y = rng.uniform(bottom - 1.0, top + 1.0, 500)
    map_rows, map_cols = terrain.world_to_cell(x, y)
    geo_rows, geo_cols = geometry.world_to_cell(x, y)
    assert np.array_equal(map_rows, geo_rows) and np.array_equal(map_cols, geo_cols)
    assert np.array_equal(map_cols, np.floor((x - ORIGIN_X) / RESOLUTION))
    inside = terrain.contains_cell(map_rows, map_cols)
    assert np.array_equal(inside, geometry.contains_cell(SHAPE, map_rows, map_cols))
    assert np.array_equal(inside, (x >= left) & (x < right) & (y >= bottom) & (y < top))
    assert 0 < inside.sum() < len(x)
    # the planner's strict conversion picks the same cell for every point on the map
    # and refuses the others, naming the extent
    for px, py, row, col, on_map in zip(x, y, map_rows, map_cols, inside):
        if on_map:
            assert geometry.cell_on_map(SHAPE, px, py) == (row, col)
        else:
            with pytest.raises(PlanningError, match=rf"goal .* m is off the map, which spans x {left:g}\.\.{right:g} m"):
                geometry.cell_on_map(SHAPE, px, py, name="goal")


def test_world_to_cell_coordinates_inverts_cell_centres(terrain):
    geometry = terrain.geometry
    rng = np.random.default_rng(5)
    # fractional cell coordinates, off the grid too: the centre of cell (r, c) is the point (r, c)
    rows = rng.uniform(-2.0, SHAPE[0] + 2.0, 400)
    cols = rng.uniform(-2.0, SHAPE[1] + 2.0, 400)
    back_rows, back_cols = geometry.world_to_cell_coordinates(*geometry.cell_centers(rows, cols))
    np.testing.assert_allclose(back_rows, rows, rtol=0, atol=1e-12)
    np.testing.assert_allclose(back_cols, cols, rtol=0, atol=1e-12)
    whole = np.indices(SHAPE)
    centres = geometry.world_to_cell_coordinates(*terrain.cell_centers(*whole))
    np.testing.assert_allclose(centres, whole, rtol=0, atol=1e-12)
    # the cell holding a point is its coordinates rounded half up (cell edges at ±0.5)
    x, y = geometry.cell_centers(rows, cols)
    r, c = geometry.world_to_cell_coordinates(x, y)
    assert np.array_equal(np.floor(r + 0.5), geometry.world_to_cell(x, y)[0])
    assert np.array_equal(np.floor(c + 0.5), geometry.world_to_cell(x, y)[1])
    # the lower-left corner of the grid is (-0.5, -0.5); a map layer sampled there by scipy
    # (order 1) at a cell's centre is that cell's value
    assert geometry.world_to_cell_coordinates(ORIGIN_X, ORIGIN_Y) == pytest.approx((-0.5, -0.5))
    from scipy import ndimage

    values = ndimage.map_coordinates(terrain.layer("elevation"), centres, order=1)
    np.testing.assert_allclose(values, terrain.layer("elevation"), rtol=1e-6, atol=1e-9)


def test_a_shared_edge_belongs_to_the_cell_above_and_to_the_right():
    geometry = GridGeometry(0.5, origin_x=-1.0, origin_y=2.0)
    rows, cols = geometry.world_to_cell(np.array([-0.5, -1.0]), np.array([3.0, 2.0]))
    assert rows.tolist() == [2, 0] and cols.tolist() == [1, 0]
    assert geometry.cell_on_map((4, 4), -0.5, 3.0) == (2, 1)
    with pytest.raises(PlanningError, match="off the map"):   # the right edge lies off the grid
        geometry.cell_on_map((4, 4), 1.0, 3.0)
    with pytest.raises(PlanningError, match="must be finite"):
        geometry.cell_on_map((4, 4), float("nan"), 3.0)


def test_plan_world_on_a_maps_geometry_gives_its_cell_centres(terrain):
    start = terrain.cell_centers(1, 2)
    goal = terrain.cell_centers(5, 9)
    world = planner.plan_world(np.ones(SHAPE), terrain.geometry, start, goal)
    assert world.found and world.geometry.frame == "odom"
    cells = world.path.cells
    assert tuple(cells[0]) == (1, 2) and tuple(cells[-1]) == (5, 9)
    x, y = terrain.cell_centers(cells[:, 0], cells[:, 1])
    assert np.array_equal(world.xy, np.stack([x, y], axis=1))


def test_geometry_refuses_what_is_not_a_grid():
    with pytest.raises(PlanningError, match="must be numbers"):
        GridGeometry("0.1")  # type: ignore[arg-type]  # a wrong type on purpose
    with pytest.raises(PlanningError, match="origin must be finite"):
        GridGeometry(0.1, origin_y=float("inf"))
