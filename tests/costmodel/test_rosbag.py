"""Runs from ROS bags (costmodel.ros.bags): simulated runs written with rosbags' own writers
(ROS 1, ROS 2 sqlite3 and MCAP) and read back by import_bag; the resampling tolerance; tf,
feet and point clouds; gaps and stops; the real grid_map bag; budgets on declared sizes."""

from __future__ import annotations


import numpy as np
import pytest
from tests.testkit.data import shared_data
from scipy.interpolate import CubicSpline

from costmodel.core.budget import BudgetError, max_cells, set_max_cells
from costmodel.core.errors import FormatError, TerrexError
from costmodel.core.resample import resample
from costmodel.core.robots import get_robot
from costmodel.ros.bags import import_bag, list_topics
from costmodel.ros.bags.runs import CMD_TIMEOUT_S, GAP_S, STOP_S
from costmodel.ros.bags.types import ODOMETRY, POINTCLOUD2, TF_TYPES, typestore
from costmodel.ros.bags.writer import (DEFAULT_START_NS, cloud_message, command_messages, imu_messages,
                                     odometry_messages, run_messages, stamps_ns, write_bag)
from costmodel.core.run import Run, Trajectory
from costmodel.ros.gridmap import gridmap_from_bag
from tests.testkit.simulated import sim_run

FEET = ("FL", "FR", "RL", "RR")



def wrapped(angle: np.ndarray) -> np.ndarray:
    return np.angle(np.exp(1j * angle))


def assert_same_trajectory(got: Trajectory, want: Trajectory, tol: float = 1e-9) -> None:
    assert len(got) == len(want)
    for name in ("t", "x", "y", "z", "roll", "pitch", "v_cmd"):
        np.testing.assert_allclose(getattr(got, name), getattr(want, name), rtol=0, atol=tol, err_msg=name)
    np.testing.assert_allclose(wrapped(got.yaw - want.yaw), 0.0, atol=tol)


def assert_same_costs(got: Run, want: Run, tol: float = 1e-9) -> None:
    assert set(got.costs) == set(want.costs)
    for method in want.costs:
        np.testing.assert_allclose(got.costs[method], want.costs[method], rtol=0, atol=tol, err_msg=method)


@pytest.mark.parametrize("ros, storage", [(1, "rosbag1"), (2, "sqlite3"), (2, "mcap")])
def test_a_simulated_run_comes_back_from_every_bag_format(tmp_path, ros, storage):
    run = sim_run()
    bag = write_bag(tmp_path / ("run.bag" if ros == 1 else "run"), run_messages(run, ros=ros), ros=ros,
                    storage=storage)
    assert {t.name: t.count for t in list_topics(bag)} == {"/odom": 200, "/cmd_vel": 200, "/imu": 200, "/grid_map": 1}
    result = import_bag(bag, get_robot("scarab2"))
    assert result.topics == {"trajectory": "/odom", "cmd": "/cmd_vel", "imu": "/imu", "map": "/grid_map",
                             "cloud": None}
    assert len(result.runs) == 1 and result.gaps == result.stops == 0 and not result.dropped
    got = result.runs[0]
    assert got.robot == "scarab2" and got.area == bag.stem and "t0=1700000000.000000000" in got.source
    assert_same_trajectory(got.trajectory, run.trajectory)
    assert_same_costs(got, run)
    assert got.map.channels == run.map.channels and got.map.frame == "map"
    for name in run.map.channels:
        np.testing.assert_array_equal(got.map.layer(name), run.map.layer(name))
    # a pose file of the bag's folder names the bag too
    if storage == "mcap":
        assert len(import_bag(bag / "run.mcap", get_robot("scarab2")).runs) == 1


def test_attitude_from_the_imu_yaw_from_the_odometry_and_stamped_commands(tmp_path):
    run = sim_run()
    tr = run.trajectory
    messages = (odometry_messages(tr, "map", attitude=False)               # planar odometry: yaw only
                + imu_messages(tr, yaw_offset=1.0)                         # the IMU's yaw has its own zero
                + command_messages(tr.t, tr.v_cmd, stamped=True)
                + [m for m in run_messages(run) if m[0] == "/grid_map"])
    bag = write_bag(tmp_path / "planar", messages)
    got = import_bag(bag, get_robot("scarab2")).runs[0]
    assert_same_trajectory(got.trajectory, tr)
    assert_same_costs(got, run)
    # without the IMU the attitude is the (planar) odometry's: no tilt at all
    flat = import_bag(bag, get_robot("scarab2"), imu="none").runs[0]
    assert (flat.trajectory.roll == 0).all() and (flat.trajectory.pitch == 0).all()


@pytest.mark.slow  # a 50 Hz odometry bag written and imported (about 0.4 s of CPU)
def test_resampling_from_jittered_50_hz_odometry_stays_within_the_interpolation_bound(tmp_path):
    run = sim_run()
    tr = run.trajectory
    rng = np.random.default_rng(0)
    t50 = np.arange(0.0, tr.t[-1] + 1e-9, 0.02)
    t50[1:-1] += rng.uniform(-0.005, 0.005, t50.size - 2)                  # stamps jitter by up to 5 ms
    truth = {name: CubicSpline(tr.t, values) for name, values in
             {"x": tr.x, "y": tr.y, "z": tr.z, "roll": tr.roll, "pitch": tr.pitch, "yaw": np.unwrap(tr.yaw)}.items()}
    fine = Trajectory(t=t50, v_cmd=np.zeros_like(t50), **{name: spline(t50) for name, spline in truth.items()})
    bag = write_bag(tmp_path / "fast", odometry_messages(fine, "map") + command_messages(tr.t, tr.v_cmd)
                    + [m for m in run_messages(run) if m[0] == "/grid_map"])
    got = import_bag(bag, get_robot("scarab2")).runs[0]
    assert len(got.trajectory) == len(tr)
    # linear interpolation between samples Δ apart is within Δ²/8 · max|f''| of the truth
    delta = np.diff(t50).max()
    dense = np.linspace(0.0, tr.t[-1], 20001)
    bound = {name: delta ** 2 / 8 * np.abs(spline(dense, 2)).max() for name, spline in truth.items()}
    for name in ("x", "y", "z", "roll", "pitch"):
        error = np.abs(getattr(got.trajectory, name) - getattr(tr, name)).max()
        assert 0 < error <= bound[name], name
    assert np.abs(wrapped(got.trajectory.yaw - tr.yaw)).max() <= bound["yaw"]
    # the tilt moves by at most the sum of the roll and pitch errors; γ by twice the larger
    tilt = np.degrees(bound["roll"] + bound["pitch"])
    np.testing.assert_allclose(got.costs["slope"], run.costs["slope"], rtol=0, atol=tilt)
    np.testing.assert_allclose(got.costs["difference"], run.costs["difference"], rtol=0,
                               atol=2 * np.degrees(max(bound["roll"], bound["pitch"])))
    np.testing.assert_allclose(got.costs["velocity"], run.costs["velocity"], rtol=0.02)


def test_legged_run_with_feet_from_tf_and_the_map_from_a_cloud(tmp_path):
    run = sim_run("spot")
    bag = write_bag(tmp_path / "spot.bag", run_messages(run, ros=1, map_as="cloud", feet=FEET), ros=1)
    with pytest.raises(TerrexError, match="--feet"):
        import_bag(bag, get_robot("spot"))
    result = import_bag(bag, get_robot("spot"), feet=FEET)
    assert result.topics["cloud"] == "/cloud" and result.topics["map"] is None
    got = result.runs[0]
    np.testing.assert_allclose(got.trajectory.feet, run.trajectory.feet, rtol=0, atol=1e-12)
    assert_same_costs(got, run)
    # the cloud of cell centres bins back onto the same world-aligned grid
    assert (got.map.origin_x, got.map.origin_y, got.map.shape) == (0.0, 0.0, run.map.shape)
    np.testing.assert_array_equal(got.map.layer("elevation"), run.map.layer("elevation"))


def test_coloured_cloud_in_a_sensor_frame_placed_by_tf(tmp_path):
    run = sim_run()
    cloud = cloud_message(run.map, DEFAULT_START_NS)
    # the same points in a sensor frame 1 m up and turned 90° about z: tf places them back
    points = np.frombuffer(cloud["data"].tobytes(), dtype=[("x", "<f4"), ("y", "<f4"), ("z", "<f4"), ("rgb", "<f4")])
    moved = points.copy()
    moved["x"], moved["y"], moved["z"] = points["y"], -points["x"], points["z"] - 1.0
    cloud.update(data=moved.view(np.uint8), header={"stamp": {"sec": 1_700_000_000, "nanosec": 0}, "frame_id": "lidar"})
    static = {"transforms": [{"header": {"frame_id": "map"}, "child_frame_id": "lidar",
                              "transform": {"translation": {"z": 1.0},
                                            "rotation": {"z": np.sin(np.pi / 4), "w": np.cos(np.pi / 4)}}}]}
    messages = [m for m in run_messages(run, map_as="none")] + [
        ("/points", POINTCLOUD2, DEFAULT_START_NS, cloud), ("/tf_static", TF_TYPES[0], DEFAULT_START_NS, static)]
    got = import_bag(write_bag(tmp_path / "sensor", messages), get_robot("scarab2")).runs[0]
    assert got.map.shape == run.map.shape and (got.map.origin_x, got.map.origin_y) == (0.0, 0.0)
    np.testing.assert_allclose(got.map.layer("elevation"), run.map.layer("elevation"), atol=1e-5)
    # colour went through 8-bit RGB at L = 50: a and b come back close, not exactly
    for name in ("a", "b"):
        assert np.nanmedian(np.abs(got.map.layer(name) - run.map.layer(name))) < 1.0


def test_trajectory_from_tf(tmp_path):
    run = sim_run()
    tr = run.trajectory
    from costmodel.ros.bags.writer import quaternions

    transforms = [("/tf", TF_TYPES[0], int(stamp), {"transforms": [{
        "header": {"stamp": {"sec": int(stamp) // 10**9, "nanosec": int(stamp) % 10**9}, "frame_id": "odom"},
        "child_frame_id": "base_link",
        "transform": {"translation": {"x": x, "y": y, "z": z}, "rotation": dict(zip("xyzw", q))}}]})
        for stamp, x, y, z, q in zip(stamps_ns(tr.t), tr.x, tr.y, tr.z, quaternions(tr.roll, tr.pitch, tr.yaw))]
    static = {"transforms": [{"header": {"frame_id": "map"}, "child_frame_id": "odom",
                              "transform": {"rotation": {"w": 1.0}}}]}
    messages = (transforms + [("/tf_static", TF_TYPES[0], DEFAULT_START_NS, static)]
                + [m for m in run_messages(run) if m[0] in ("/cmd_vel", "/grid_map")])
    bag = write_bag(tmp_path / "tf", messages)
    with pytest.raises(FormatError, match="--tf WORLD,BODY"):
        import_bag(bag, get_robot("scarab2"))
    # the map is in "map", the poses in "odom": the static map → odom transform links them
    got = import_bag(bag, get_robot("scarab2"), tf=("odom", "base_link"), imu="none").runs[0]
    assert_same_trajectory(got.trajectory, tr, tol=1e-9)
    assert_same_costs(got, run)


@pytest.mark.slow  # three bags written and imported (about 0.5 s of CPU)
def test_runs_split_at_gaps_and_stops(tmp_path):
    run = sim_run()
    tr = run.trajectory
    gap = (tr.t > 5.0) & (tr.t < 5.0 + 2 * GAP_S)            # 0.9 s without odometry
    odom = [m for m, drop in zip(odometry_messages(tr, "map"), gap) if not drop]
    messages = odom + command_messages(tr.t, tr.v_cmd) + [m for m in run_messages(run) if m[0] == "/grid_map"]
    result = import_bag(write_bag(tmp_path / "gap", messages), get_robot("scarab2"), imu="none")
    assert result.gaps == 1 and [len(r.trajectory) for r in result.runs] == [51, int((~gap).sum()) - 51]
    first, second = result.runs
    np.testing.assert_allclose(second.trajectory.x, tr.x[tr.t > 5.0 + 2 * GAP_S - 0.05], atol=1e-9)
    np.testing.assert_allclose(first.costs["slope"], run.costs["slope"][:51], atol=1e-9)

    # a stop: 4 s standing still without a command in the middle of the run
    k = 100
    hold = int(round(4.0 * 10))
    t = np.arange(len(tr) + hold) * 0.1
    index = np.concatenate([np.arange(k), np.full(hold, k), np.arange(k, len(tr))])
    stopped = Trajectory(t=t, x=tr.x[index], y=tr.y[index], z=tr.z[index], roll=tr.roll[index],
                         pitch=tr.pitch[index], yaw=tr.yaw[index], v_cmd=np.where(
                             (np.arange(t.size) >= k) & (np.arange(t.size) < k + hold), 0.0, tr.v_cmd[index]))
    messages = (odometry_messages(stopped, "map") + command_messages(stopped.t, stopped.v_cmd)
                + [m for m in run_messages(run) if m[0] == "/grid_map"])
    result = import_bag(write_bag(tmp_path / "stop", messages), get_robot("scarab2"))
    assert result.stops == 1 and result.gaps == 0 and len(result.runs) == 2
    kept = sum(len(r.trajectory) for r in result.runs)
    assert len(t) - hold - 10 <= kept < len(t) - STOP_S * 10      # the still poses went (± the 1 s frame)
    assert all((r.trajectory.v_cmd > 0).mean() > 0.9 for r in result.runs)


def test_commands_time_out(tmp_path):
    run = sim_run()
    tr = run.trajectory
    # commands only during the first 5 s: later poses have none (v_cmd 0) after the timeout
    early = tr.t <= 5.0
    messages = (odometry_messages(tr, "map") + command_messages(tr.t[early], tr.v_cmd[early])
                + [m for m in run_messages(run) if m[0] == "/grid_map"])
    got = import_bag(write_bag(tmp_path / "cmd", messages), get_robot("scarab2")).runs[0]
    v = got.trajectory.v_cmd
    np.testing.assert_array_equal(v[tr.t <= 5.0 + CMD_TIMEOUT_S + 1e-9][:51], tr.v_cmd[:51])
    assert (v[tr.t > 5.0 + CMD_TIMEOUT_S + 1e-9] == 0).all() and (v[(tr.t > 5.0) & (tr.t <= 6.0)] == tr.v_cmd[50]).all()
    assert np.isnan(got.costs["velocity"][tr.t > 6.5]).all()


@pytest.mark.slow  # the real grid_map bag read and a 151-pose ROS 1 bag written and imported (about 0.5 s of CPU)
def test_real_grid_map_bag_as_the_map_of_a_drive(tmp_path):
    from rosbags.rosbag1 import Writer

    source = shared_data("grid_map") / "grid_map.bag"
    assert [(t.name, t.msgtype, t.count) for t in list_topics(source)] == [("/grid_map", "grid_map_msgs/msg/GridMap", 1)]
    # a straight drive along the map (x = 0, y from -1.5 to 1.5 m at 0.2 m/s), with the real GridMap
    t = np.arange(151) * 0.1
    drive = Trajectory(t=t, x=np.zeros_like(t), y=-1.5 + 0.2 * t, z=np.zeros_like(t), roll=np.zeros_like(t),
                       pitch=np.zeros_like(t), yaw=np.full_like(t, np.pi / 2), v_cmd=np.full_like(t, 0.2))
    bag = tmp_path / "drive.bag"
    store = typestore(1)
    from costmodel.ros.bags.reader import open_bag
    from costmodel.ros.bags.types import build_message

    with open_bag(source) as reader:
        (connection, _, raw), = list(reader.messages())
    with Writer(bag) as writer:
        grid = writer.add_connection("/elevation_map", connection.msgtype, msgdef=connection.msgdef.data,
                                     md5sum=connection.digest)
        writer.write(grid, DEFAULT_START_NS, raw)
        for topic, msgtype, stamp, value in odometry_messages(drive, "map") + command_messages(t, drive.v_cmd):
            if topic not in {c.topic for c in writer.connections}:
                writer.add_connection(topic, msgtype, typestore=store)
            conn = next(c for c in writer.connections if c.topic == topic)
            writer.write(conn, stamp, store.serialize_ros1(build_message(store, msgtype, value), msgtype))
    real = gridmap_from_bag(source)
    result = import_bag(bag, get_robot("pioneer3at"), imu="none")
    got = result.runs[0]
    assert result.topics["map"] == "/elevation_map" and len(got.trajectory) == 151
    expected = resample(real, 0.075)                    # the robot's grid, anchored at the map's origin
    assert got.map.shape == expected.shape == (48, 16) and got.map.origin_x == real.origin_x
    np.testing.assert_array_equal(got.map.layer("elevation"), expected.layer("elevation"))
    native = import_bag(bag, get_robot("pioneer3at"), imu="none", resolution=0.03).runs[0].map
    np.testing.assert_array_equal(native.layer("elevation"), real.layer("elevation"))
    assert np.isfinite(got.costs["velocity"]).all() and (got.costs["slope"] == got.costs["slope"][0]).all()


def test_declared_sizes_are_checked_against_the_cell_budget(tmp_path):
    run = sim_run()
    cloud = cloud_message(run.map, DEFAULT_START_NS)
    before = max_cells()
    try:
        set_max_cells(5_000)
        with pytest.raises(BudgetError, match="/grid_map: grid_map info.length_y x info.length_x"):
            import_bag(write_bag(tmp_path / "g", run_messages(run)), get_robot("scarab2"))
        cloud.update(height=100, width=cloud["width"] // 100 + 1, row_step=0)     # declares 100 x 115 points
        bag = write_bag(tmp_path / "c", run_messages(run, map_as="none") + [("/cloud", POINTCLOUD2, DEFAULT_START_NS,
                                                                              cloud)])
        with pytest.raises(BudgetError, match="/cloud: PointCloud2 height x width"):
            import_bag(bag, get_robot("scarab2"))
    finally:
        set_max_cells(before)


@pytest.mark.slow  # a dozen hostile bags written and read (about 1.3 s)
def test_bad_bags(tmp_path):
    run = sim_run()
    bag = write_bag(tmp_path / "ok", run_messages(run))
    with pytest.raises(FormatError, match="--odom /cmd_vel: topic /cmd_vel holds geometry_msgs/msg/Twist"):
        import_bag(bag, get_robot("scarab2"), odom="/cmd_vel")
    with pytest.raises(FormatError, match="--cmd /twist: the bag has no topic /twist"):
        import_bag(bag, get_robot("scarab2"), cmd="/twist")
    no_cmd = write_bag(tmp_path / "nocmd", [m for m in run_messages(run) if m[0] != "/cmd_vel"])
    with pytest.raises(FormatError, match="velocity cost, which needs the commanded speed"):
        import_bag(no_cmd, get_robot("scarab2"))
    two = write_bag(tmp_path / "two", run_messages(run) + [("/odom2", ODOMETRY, m[2], m[3])
                                                           for m in odometry_messages(run.trajectory, "map")])
    with pytest.raises(FormatError, match=r"several nav_msgs/msg/Odometry topics \(/odom, /odom2\): choose one with --odom"):
        import_bag(two, get_robot("scarab2"))
    assert len(import_bag(two, get_robot("scarab2"), odom="/odom2").runs) == 1
    sparse = write_bag(tmp_path / "sparse", [m for m in run_messages(run) if m[0] != "/odom"]
                       + odometry_messages(run.trajectory, "map")[::10])      # odometry at 1 Hz: all gaps
    with pytest.raises(FormatError, match=r"/odom: no stretch of at least 2 s .* gaps"):
        import_bag(sparse, get_robot("scarab2"))
    empty = cloud_message(run.map, DEFAULT_START_NS)
    empty.update(width=0, row_step=0, data=np.zeros(0, np.uint8))
    no_points = write_bag(tmp_path / "empty", run_messages(run, map_as="none")
                          + [("/cloud", POINTCLOUD2, DEFAULT_START_NS, empty)])
    with pytest.raises(FormatError, match="/cloud: the point cloud"):
        import_bag(no_points, get_robot("scarab2"))
    no_map = write_bag(tmp_path / "nomap", run_messages(run, map_as="none"))
    with pytest.raises(FormatError, match="no map"):
        import_bag(no_map, get_robot("scarab2"))
    blind = [m for m in run_messages(run) if m[0] != "/imu"] + [
        (topic, kind, stamp, {**value, "orientation_covariance": [-1.0] + [0.0] * 8})
        for topic, kind, stamp, value in imu_messages(run.trajectory)]            # an IMU without orientation
    blind = write_bag(tmp_path / "blind", blind)
    with pytest.raises(FormatError, match="/imu: the IMU gives no orientation"):
        import_bag(blind, get_robot("scarab2"), imu="/imu")
    found = import_bag(blind, get_robot("scarab2"))                         # found by type: left out
    assert found.topics["imu"] is None
    assert_same_trajectory(found.runs[0].trajectory, run.trajectory)
    with pytest.raises(TerrexError, match="not both"):
        import_bag(bag, get_robot("scarab2"), odom="/odom", tf=("map", "base_link"))
    (tmp_path / "broken.bag").write_bytes(b"#ROSBAG V2.0\n" + b"\0" * 100)
    with pytest.raises(FormatError, match="broken.bag: not a readable ROS 1 bag"):
        import_bag(tmp_path / "broken.bag", get_robot("scarab2"))
    with pytest.raises(FormatError, match="no such bag"):
        import_bag(tmp_path / "nowhere.bag", get_robot("scarab2"))
