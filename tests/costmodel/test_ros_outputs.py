"""ROS-native outputs: grid_map round trips (both ROS layouts, and the real grid_map bag), the
nav2 and OccupancyGrid scalings, nav_msgs/Path headings, and the MCAP bag read back."""

from __future__ import annotations

import json

import numpy as np
import pytest
from tests.testkit.data import shared_data

from costmodel.ros import outputs as ros_outputs
from costmodel.core.errors import MapError
from costmodel.ros.bags.reader import list_topics, open_bag
from costmodel.ros.bags.writer import OUTPUT_TOPICS, mcap_bytes, output_messages, write_bag
from costmodel.ros.gridmap import gridmap_from_bag, gridmap_from_json
from costmodel.core.terrain_map import TerrainMap


def sample_map(height: int = 7, width: int = 11) -> TerrainMap:
    """Layers whose values encode their cell, with unknown cells, off a round origin."""
    rows, cols = np.mgrid[0:height, 0:width].astype(np.float32)
    elevation = rows * 0.1 + cols * 0.01
    elevation[2, 3] = np.nan
    a = cols - 5.0
    a[0, 0] = np.nan
    return TerrainMap({"elevation": elevation, "a": a, "b": rows + 0.5}, 0.05, -1.234, 2.5, "odom")


def assert_same_map(got: TerrainMap, want: TerrainMap) -> None:
    assert got.channels == want.channels and got.shape == want.shape and got.frame == want.frame
    assert got.resolution == want.resolution
    assert got.origin_x == pytest.approx(want.origin_x, abs=1e-12)
    assert got.origin_y == pytest.approx(want.origin_y, abs=1e-12)
    for name in want.channels:
        np.testing.assert_array_equal(got.layer(name), want.layer(name))


@pytest.mark.parametrize("fmt", ["grid_map", "grid_map_ros1"])
def test_grid_map_output_reads_back_to_the_same_map(fmt):
    terrain = sample_map()
    costs = np.where(np.isnan(terrain.layer("elevation")), np.nan, 1.5 + terrain.layer("b")).astype(np.float32)
    sigma = np.full(terrain.shape, 0.25, dtype=np.float32)
    message = json.loads(json.dumps(ros_outputs.costmap_message(fmt, costs, terrain, sigma=sigma)))
    if fmt == "grid_map":
        assert message["header"]["frame_id"] == "odom" and "header" not in message["info"]
        assert set(message["header"]["stamp"]) == {"sec", "nanosec"}
    else:
        assert "header" not in message and message["info"]["header"]["frame_id"] == "odom"
        assert set(message["info"]["header"]["stamp"]) == {"secs", "nsecs"}
    assert message["layers"] == ["elevation", "a", "b", "cost", "cost_sigma"]
    assert message["data"][0]["layout"]["dim"][0] == {"label": "column_index", "size": 7, "stride": 77}
    back = gridmap_from_json(message)
    assert_same_map(TerrainMap({k: back.layers[k] for k in terrain.channels}, back.resolution, back.origin_x,
                               back.origin_y, back.frame), terrain)
    np.testing.assert_array_equal(back.layer("cost"), costs)
    np.testing.assert_array_equal(back.layer("cost_sigma"), sigma)


def test_grid_map_output_of_the_real_bag_round_trips():
    terrain = gridmap_from_bag(shared_data("grid_map") / "grid_map.bag")
    for ros in (1, 2):
        assert_same_map(gridmap_from_json(json.loads(json.dumps(ros_outputs.gridmap_message(terrain, ros=ros)))),
                        terrain)


def test_nav2_costmap_mapping_is_exact():
    costs = np.array([[0.5, 1.0, 5.5, 9.99], [10.0, 12.0, np.nan, 1.0 + 9 / 252 * 0.4]])
    values = ros_outputs.nav2_costmap_values(costs)
    np.testing.assert_array_equal(values, [[0, 0, 126, 252], [254, 254, 255, 0]])
    assert values.dtype == np.uint8
    assert ros_outputs.nav2_costmap_values(np.array([[3.0]]), free=2.0, lethal=4.0)[0, 0] == 126
    # inflation: cells within 1.5 cells of a lethal one become 253, lethal and unknown stay
    grid = np.full((5, 5), 2.0)
    grid[2, 2] = 10.0
    grid[0, 0] = np.nan
    inflated = ros_outputs.nav2_costmap_values(grid, inflation_cells=1.5)
    assert inflated[2, 2] == 254 and inflated[0, 0] == 255
    assert (inflated[1:4, 1:4][np.ones((3, 3), bool) ^ (np.arange(9).reshape(3, 3) == 4)] == 253).all()
    assert inflated[2, 4] == round(252 / 9) and inflated[0, 2] == round(252 / 9)
    assert 253 not in ros_outputs.nav2_costmap_values(grid)       # 253 only with inflation
    with pytest.raises(MapError, match="lethal"):
        ros_outputs.nav2_costmap_values(grid, free=5, lethal=5)


def test_nav2_and_occupancy_messages():
    terrain = sample_map()
    costs = np.linspace(0.0, 11.0, terrain.shape[0] * terrain.shape[1]).reshape(terrain.shape)
    costs[1, 1] = np.nan
    nav2 = ros_outputs.nav2_costmap_message(costs, terrain)
    meta = nav2["metadata"]
    assert (meta["size_x"], meta["size_y"], meta["resolution"]) == (11, 7, 0.05)
    assert meta["origin"]["position"] == {"x": -1.234, "y": 2.5, "z": 0.0}
    assert nav2["header"]["frame_id"] == "odom" and nav2["data"][1 * 11 + 1] == 255   # row-major from the origin
    grid = ros_outputs.occupancy_grid_message(costs, terrain)
    assert (grid["info"]["width"], grid["info"]["height"]) == (11, 7) and grid["data"][12] == -1
    with pytest.raises(MapError, match="shape"):
        ros_outputs.nav2_costmap_message(costs[:3], terrain)


def test_path_message_headings():
    xy = np.array([[0.0, 0.0], [1.0, 0.0], [1.0, 1.0], [0.0, 2.0]])
    yaw = np.array([0.0, np.pi / 2, 3 * np.pi / 4, 3 * np.pi / 4])
    message = ros_outputs.path_message(xy, yaw, "map")
    poses = message["poses"]
    assert len(poses) == 4 and message["header"]["frame_id"] == "map"
    for pose, (x, y), angle in zip(poses, xy, yaw):
        q = pose["pose"]["orientation"]
        assert pose["pose"]["position"] == {"x": x, "y": y, "z": 0.0}
        assert q["x"] == q["y"] == 0.0 and 2 * np.arctan2(q["z"], q["w"]) == pytest.approx(angle)
    assert set(ros_outputs.path_message(xy, yaw, "map", ros=1)["header"]) == {"seq", "stamp", "frame_id"}
    with pytest.raises(MapError, match="heading"):
        ros_outputs.path_message(xy, yaw[:2], "map")


@pytest.mark.slow  # an MCAP bag written and read back (about 1 s)
def test_mcap_bag_holds_map_costmap_and_path(tmp_path):
    terrain = sample_map()
    costs = (1.0 + terrain.layer("b")).astype(np.float32)
    xy = np.array([[-1.2, 2.6], [-1.0, 2.7]])
    bag = write_bag(tmp_path / "out", output_messages(terrain, costs, path_xy=xy, path_yaw=np.array([0.5, 0.5]),
                                                      stamp_ns=1_700_000_000_123_000_000), ros=2, storage="mcap")
    assert (bag / "out.mcap").is_file()
    topics = {t.name: (t.msgtype, t.count) for t in list_topics(bag)}
    assert topics == {OUTPUT_TOPICS["map"]: ("grid_map_msgs/msg/GridMap", 1),
                      OUTPUT_TOPICS["costmap"]: ("nav_msgs/msg/OccupancyGrid", 1),
                      OUTPUT_TOPICS["nav2_costmap"]: ("nav2_msgs/msg/Costmap", 1),
                      OUTPUT_TOPICS["path"]: ("nav_msgs/msg/Path", 1)}
    from costmodel.ros.gridmap import message_to_dict

    with open_bag(bag) as reader:
        messages = {c.topic: reader.deserialize(raw, c.msgtype) for c, _, raw in reader.messages()}
    back = gridmap_from_json(message_to_dict(messages[OUTPUT_TOPICS["map"]]))
    assert_same_map(TerrainMap({k: back.layers[k] for k in terrain.channels}, back.resolution, back.origin_x,
                               back.origin_y, back.frame), terrain)
    np.testing.assert_array_equal(back.layer("cost"), costs)
    grid = messages[OUTPUT_TOPICS["costmap"]]
    np.testing.assert_array_equal(grid.data, ros_outputs.occupancy_values(costs).ravel())
    assert grid.header.stamp.sec == 1_700_000_000 and grid.header.stamp.nanosec == 123_000_000
    nav2 = messages[OUTPUT_TOPICS["nav2_costmap"]]
    np.testing.assert_array_equal(nav2.data, ros_outputs.nav2_costmap_values(costs).ravel())
    path = messages[OUTPUT_TOPICS["path"]]
    assert [(p.pose.position.x, p.pose.position.y) for p in path.poses] == [(-1.2, 2.6), (-1.0, 2.7)]
    assert path.poses[0].pose.orientation.z == pytest.approx(np.sin(0.25))


def test_mcap_bytes_are_the_bags_file(tmp_path):
    terrain = sample_map()
    messages = output_messages(terrain, np.ones(terrain.shape, np.float32))
    data = mcap_bytes(messages)
    assert data[:8] == data[-8:] == b"\x89MCAP0\r\n"
    assert data == (write_bag(tmp_path / "terrex", messages) / "terrex.mcap").read_bytes()   # deterministic


def test_lethal_p_marks_cells_above_it_lethal_in_nav2_and_occupancy():
    from costmodel.ros.outputs import lethal_cells, nav2_costmap_values, occupancy_values, output_layers

    p = np.array([[0.1, 0.5, 0.9], [np.nan, 0.3, 0.51]])
    stuck = lethal_cells(p, 0.5)
    np.testing.assert_array_equal(stuck, [[False, False, True], [False, False, True]])
    nav2 = nav2_costmap_values(p, 0.0, 1.0, stuck=stuck, inflation_cells=1.0)
    assert nav2[0, 2] == nav2[1, 2] == 254 and nav2[1, 0] == 255
    assert nav2[0, 1] == 253 and nav2[0, 0] == round(252 * 0.1)     # inflated next to a stuck cell; scaled P
    occupancy = occupancy_values(p, 0.0, 1.0, stuck)
    assert occupancy.tolist() == [[10, 50, 100], [-1, 30, 100]]
    assert lethal_cells(p, None) is None
    assert set(output_layers(p, p, p)) == {"cost", "cost_sigma", "p_stuck"}
    assert set(output_layers(p, p, p, cost_layer="p_stuck")) == {"p_stuck", "p_stuck_sigma"}
    for bad in (1.5, -0.1):
        with pytest.raises(MapError, match="probability"):
            lethal_cells(p, bad)
    with pytest.raises(MapError, match="traversability model"):
        lethal_cells(None, 0.5)
