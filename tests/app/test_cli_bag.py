"""`terrex import-bag`, `export-bag`, `robot`, `map resample`, `costmap --format/--resample-back`
and `plan --format`: what they write, and one `terrex: error:` line for each kind of bad input."""

from __future__ import annotations

import json

import numpy as np
import pytest
from tests.testkit.data import shared_data
from tests.testkit.simulated import sim_run
from tests.testkit.synthetic import synthetic_run

from app.cli.main import main
from costmodel.io.h5files import read_map, read_run, write_map, write_run
from costmodel.ros.bags.types import POINTCLOUD2
from costmodel.ros.bags.writer import DEFAULT_START_NS, cloud_message, odometry_messages, run_messages, write_bag
from costmodel.ros.gridmap import gridmap_from_json
from costmodel.core.terrain_map import TerrainMap


@pytest.fixture(autouse=True)
def config_home(tmp_path, monkeypatch):
    """Profiles go to a folder of the test, never to the user's ~/.config."""
    monkeypatch.setenv("XDG_CONFIG_HOME", str(tmp_path / "config"))
    return tmp_path / "config" / "terrex" / "robots"


def run_cli(capsys, *argv) -> tuple[int, str, list[str]]:
    status = main([str(a) for a in argv])
    out, err = capsys.readouterr()
    return status, out, [line for line in err.splitlines() if "terrex: error" in line]


def test_list_topics_of_the_real_grid_map_bag(capsys):
    bag = shared_data("grid_map") / "grid_map.bag"
    status, out, _ = run_cli(capsys, "import-bag", bag, "--list")
    assert status == 0 and out.split() == ["/grid_map", "grid_map_msgs/msg/GridMap", "1"]
    status, out, _ = run_cli(capsys, "import-bag", bag, "--list", "--json")
    assert json.loads(out)["topics"] == [{"name": "/grid_map", "type": "grid_map_msgs/msg/GridMap", "count": 1}]


@pytest.mark.slow  # a simulated run written to an MCAP bag and imported back through the CLI (about 0.8 s of CPU)
def test_export_then_import_a_ros2_bag(tmp_path, capsys):
    run_file = write_run(tmp_path / "sim.h5", sim_run())
    status, out, _ = run_cli(capsys, "export-bag", run_file, "--out", tmp_path / "bag", "--map-as", "cloud")
    assert status == 0 and json.loads(out)["ros"] == 2 and (tmp_path / "bag" / "bag.mcap").is_file()
    status, out, _ = run_cli(capsys, "import-bag", tmp_path / "bag", "--robot", "scarab2", "--out", tmp_path / "runs")
    summary = json.loads(out)
    assert status == 0 and summary["topics"]["cloud"] == "/cloud" and summary["runs"][0]["poses"] == 200
    run = read_run(tmp_path / "runs" / "bag_000.h5")
    assert run.robot == "scarab2" and set(run.costs) == {"velocity", "slope", "difference", "traversable"}
    np.testing.assert_allclose(run.trajectory.x, sim_run().trajectory.x, atol=1e-9)


def test_robot_profiles(config_home, tmp_path, capsys):
    status, out, _ = run_cli(capsys, "robot", "add", "rover", "--footprint", "0.6,0.45", "--channels", "elevation",
                             "--methods", "slope,velocity", "--window", "0.75m", "--mass", "20")
    added = json.loads(out)
    assert status == 0 and added["window"] == 10 and added["default_cost"] == "slope"
    stored = json.loads((config_home / "rover.json").read_text())
    assert stored == {"kind": "custom", "window": 10, "channels": ["elevation"], "cost_methods": ["slope", "velocity"],
                      "default_cost": "slope", "footprint": [0.6, 0.45], "mass": 20.0, "resolution": 0.075,
                      "window_m": 0.75, "mirror_symmetric": True, "window_frame": "map", "window_ahead": 0,
                      "window_ahead_m": 0.0}
    # without a window: the fewest cells covering the footprint's longer side
    status, out, _ = run_cli(capsys, "robot", "add", "crawler", "--footprint", "1.0,0.5", "--channels",
                             "elevation,a,b", "--methods", "velocity", "--resolution", "0.05",
                             "--profiles", tmp_path / "elsewhere")
    assert status == 0 and json.loads(out)["window"] == 20 and (tmp_path / "elsewhere" / "crawler.json").is_file()
    status, out, _ = run_cli(capsys, "robot", "add", "tank", "--footprint", "0.6,0.45", "--channels", "elevation",
                             "--methods", "slope", "--window-frame", "robot", "--window-ahead", "0.3m", "--asymmetric",
                             "--profiles", tmp_path / "elsewhere")
    tank = json.loads(out)
    assert status == 0 and (tank["window_frame"], tank["window_ahead"], tank["mirror_symmetric"]) == ("robot", 4, False)
    status, out, _ = run_cli(capsys, "robot", "list", "--json")
    names = {r["name"]: r["source"] for r in json.loads(out)["robots"]}
    assert names["scarab2"] == "built-in" and names["rover"].endswith("rover.json") and "crawler" not in names
    status, out, _ = run_cli(capsys, "robot", "show", "rover")
    assert status == 0 and json.loads(out)["footprint"] == [0.6, 0.45]
    status, out, _ = run_cli(capsys, "robot", "remove", "rover")
    assert status == 0 and not (config_home / "rover.json").exists()


@pytest.mark.parametrize("argv, message", [
    (["--window", "1.0m"], "window: 1 m is 13.33 cells of 0.075 m, not a whole number of cells"),
    (["--window", "6"], "window: 6 cells of 0.075 m (0.45 m) do not cover the footprint's 0.6 m"),
    (["--window", "8.5"], "window: 8.5 cells is not a whole number"),
    (["--methods", "speed"], "cost_methods: unknown cost method 'speed'"),
    (["--channels", "elevation,elevation"], "channels must not repeat"),
    (["--footprint", "0.6"], "--footprint must be LENGTH,WIDTH"),
    (["--default-cost", "angle"], "default_cost 'angle' is not one of the cost methods"),
    (["--resolution", "0"], "resolution must be a positive number"),
])
def test_bad_profiles_are_one_error_line(capsys, argv, message):
    base = {"--footprint": "0.6,0.45", "--channels": "elevation", "--methods": "velocity,slope"}
    options = dict(zip(argv[::2], argv[1::2]))
    args = [item for key, value in {**base, **options}.items() for item in (key, value)]
    status, _, errors = run_cli(capsys, "robot", "add", "rover", *args)
    assert status == 1 and len(errors) == 1 and message in errors[0], errors


def test_robot_names_and_built_ins(capsys):
    for argv, message in [(["robot", "add", "spot", "--footprint", "1,1", "--channels", "elevation", "--methods",
                            "angle"], "built-in robot"),
                          (["robot", "add", "../x", "--footprint", "1,1", "--channels", "elevation", "--methods",
                            "angle"], "robot name '../x'"),
                          (["robot", "remove", "scarab2"], "cannot be removed"),
                          (["robot", "show", "nobody"], "unknown robot 'nobody'")]:
        status, _, errors = run_cli(capsys, *argv)
        assert status == 1 and len(errors) == 1 and message in errors[0], errors
    run_cli(capsys, "robot", "add", "rover", "--footprint", "0.5,0.4", "--channels", "elevation", "--methods", "slope")
    status, _, errors = run_cli(capsys, "robot", "add", "rover", "--footprint", "0.5,0.4", "--channels", "elevation",
                                "--methods", "slope")
    assert status == 1 and "exists already" in errors[0]


@pytest.mark.slow  # hostile bags through the CLI (about 1 s)
def test_bad_bags_are_one_error_line(tmp_path, capsys):
    run = sim_run()
    good = write_bag(tmp_path / "good", run_messages(run))
    sparse = write_bag(tmp_path / "sparse", [m for m in run_messages(run) if m[0] != "/odom"]
                       + odometry_messages(run.trajectory, "map")[::10])
    empty = cloud_message(run.map, DEFAULT_START_NS)
    empty.update(width=0, row_step=0, data=np.zeros(0, np.uint8))
    no_points = write_bag(tmp_path / "empty", run_messages(run, map_as="none")
                          + [("/cloud", POINTCLOUD2, DEFAULT_START_NS, empty)])
    out = tmp_path / "runs"
    cases = [
        ([good, "--robot", "scarab2", "--out", out, "--odom", "/odometry"], "the bag has no topic /odometry"),
        ([good, "--robot", "scarab2", "--out", out, "--imu", "/odom"], "topic /odom holds nav_msgs/msg/Odometry, "
                                                                       "the attitude needs sensor_msgs/msg/Imu"),
        ([good, "--robot", "scarab2", "--out", out, "--map", "/imu"], "topic /imu holds sensor_msgs/msg/Imu"),
        ([sparse, "--robot", "scarab2", "--out", out], "/odom: no stretch of at least 2 s"),
        ([no_points, "--robot", "scarab2", "--out", out], "/cloud: the point cloud(s) hold no points"),
        ([good, "--robot", "nobody", "--out", out], "unknown robot 'nobody'"),
        ([good, "--robot", "scarab2"], "needs --robot NAME and --out DIR"),
        ([tmp_path / "nowhere.bag", "--list"], "no such bag"),
        ([good, "--robot", "spot", "--out", out], "angle cost, which needs foot positions"),
    ]
    for argv, message in cases:
        status, _, errors = run_cli(capsys, "import-bag", *argv)
        assert status == 1 and len(errors) == 1 and message in errors[0], (argv, errors)
    assert not out.exists()                                    # nothing written on bad input


def test_custom_robot_trains_transfers_and_scores_maps_at_any_resolution(tmp_path, capsys):
    runs = tmp_path / "runs"
    for seed in range(3):
        run = synthetic_run(seed, size=40, poses=200)
        run.robot = "rover"
        write_run(runs / f"run{seed}.h5", run)
    profiles = tmp_path / "profiles"
    run_cli(capsys, "robot", "add", "rover", "--footprint", "0.7,0.5", "--channels", "elevation,a,b", "--methods",
            "velocity", "--window", "10", "--profiles", profiles)
    status, _, errors = run_cli(capsys, "train", "--robot", "rover", "--data", runs, "--epochs", "1", "--out",
                                tmp_path / "model")
    assert status == 1 and "unknown robot 'rover'" in errors[0]          # not in the default folder
    status, _, _ = run_cli(capsys, "train", "--robot", "rover", "--data", runs, "--epochs", "1", "--out",
                           tmp_path / "model", "--profiles", profiles)
    card = json.loads((tmp_path / "model" / "card.json").read_text())
    assert status == 0 and card["window"] == 10 and card["cost_method"] == "velocity"
    assert card["robot_profile"] == {"name": "rover", "kind": "custom", "window": 10,
                                     "channels": ["elevation", "a", "b"], "cost_methods": ["velocity"],
                                     "default_cost": "velocity", "footprint": [0.7, 0.5], "mass": None,
                                     "resolution": 0.075, "window_m": 0.75, "mirror_symmetric": True,
                                     "window_frame": "map", "window_ahead": 0, "window_ahead_m": 0.0}
    status, out, _ = run_cli(capsys, "transfer", "--teacher", tmp_path / "model", "--robot", "rover", "--data", runs,
                             "--frozen", "4", "--epochs", "1", "--out", tmp_path / "student", "--profiles", profiles,
                             "--json")
    assert status == 0 and json.loads((tmp_path / "student" / "card.json").read_text())["robot_profile"]["window"] == 10

    # a map at half the model's cell size: scored on the model's grid, or back on the map's
    coarse = synthetic_run(7, size=40).map
    fine = TerrainMap({n: np.kron(v, np.ones((2, 2))) for n, v in coarse.layers.items()}, 0.0375, 1.0, 2.0, "odom")
    map_file = write_map(tmp_path / "fine.h5", fine)
    status, out, _ = run_cli(capsys, "costmap", "--model", tmp_path / "model", "--map", map_file, "--out",
                             tmp_path / "cost.npy")
    summary = json.loads(out)
    assert status == 0 and summary["shape"] == [40, 40] and summary["resampled_from"] == 0.0375
    assert summary["resolution"] == 0.075 and summary["origin"] == [1.0, 2.0] and summary["frame"] == "odom"
    on_model_grid = np.load(tmp_path / "cost.npy")
    status, out, _ = run_cli(capsys, "costmap", "--model", tmp_path / "model", "--map", map_file, "--out",
                             tmp_path / "back.json", "--format", "grid_map_ros1", "--resample-back")
    back = gridmap_from_json(json.loads((tmp_path / "back.json").read_text()))
    assert status == 0 and back.shape == (80, 80) and back.resolution == 0.0375 and back.frame == "odom"
    np.testing.assert_array_equal(back.layer("cost"), np.kron(on_model_grid, np.ones((2, 2))))
    np.testing.assert_array_equal(back.layer("elevation"), fine.layer("elevation"))

    # plan on it, in metres, out as a ROS 1 nav_msgs/Path
    status, out, _ = run_cli(capsys, "plan", "--costmap", tmp_path / "back.json", "--world", "--start", "1.5,2.5",
                             "--goal", "3.5,4.5", "--format", "path_ros1", "--out", tmp_path / "path.json", "--json")
    path = json.loads((tmp_path / "path.json").read_text())
    assert status == 0 and json.loads(out)["found"] and set(path["header"]["stamp"]) == {"secs", "nsecs"}
    assert path["header"]["frame_id"] == "odom" and abs(path["poses"][-1]["pose"]["position"]["x"] - 3.5) < 0.04
    for argv, message in [(["--costmap", tmp_path / "cost.npy", "--world", "--start", "1,2", "--goal", "3,4"],
                           "needs a costmap that carries its grid"),
                          (["--costmap", tmp_path / "back.json", "--start", "1.5,2", "--goal", "3,4"],
                           "a cell is two integers"),
                          (["--costmap", tmp_path / "back.json", "--world", "--start", "0,0", "--goal", "3,4"],
                           "start (0, 0) m is off the map"),
                          (["--costmap", tmp_path / "back.json", "--start", "10,10", "--goal", "30,30",
                            "--format", "path"], "--format path needs --out")]:
        status, _, errors = run_cli(capsys, "plan", *argv)
        assert status == 1 and len(errors) == 1 and message in errors[0], errors


def test_map_resample_command(tmp_path, capsys):
    source = shared_data("grid_map") / "grid_map.bag"
    status, out, _ = run_cli(capsys, "map", "resample", source, "--resolution", "0.075", "--out", tmp_path / "m.h5")
    summary = json.loads(out)
    assert status == 0 and summary["shape"] == [48, 16] and summary["origin"] == [-0.6, -1.7999999999999998]
    assert read_map(tmp_path / "m.h5").resolution == 0.075
    status, _, errors = run_cli(capsys, "map", "resample", source, "--resolution", "-1", "--out", tmp_path / "x.h5")
    assert status == 1 and "resolution must be a positive number" in errors[0]
