"""The simulator: determinism, run shape, plausible physics, the CLI."""

from __future__ import annotations

import functools
import time

import numpy as np
import pytest
from scipy import ndimage, stats

from app.cli.main import main
from costmodel import read_run
from costmodel.core.costs import C_MAX, adjust, compute_costs, tilt_deg
from costmodel.core.errors import TerrexError
from costmodel.core.robots import get_robot
from costmodel.core.run import POSE_RATE_HZ
from costmodel.sim import AREA_NAMES, demo, generate_terrain, get_body, simulate_run, simulate_runs
from costmodel.sim.physics import STUCK_FACTOR, terrain_response
from costmodel.sim.terrain import SimTerrain
from tests.testkit.simulated import uniform_terrain
from tests.testkit.timing import loaded_limit


def arrays_of(run) -> dict[str, np.ndarray]:
    out = {f"map/{k}": v for k, v in run.map.layers.items()}
    out.update({f"costs/{k}": v for k, v in run.costs.items()})
    for name in ("t", "x", "y", "z", "roll", "pitch", "yaw", "v_cmd", "feet"):
        out[name] = getattr(run.trajectory, name)
    return out


@pytest.fixture(scope="module")
def terrain() -> SimTerrain:
    return generate_terrain(7)


@pytest.fixture(scope="module")
def runs(terrain) -> dict:
    return {robot: simulate_run(terrain, robot, 7) for robot in ("scarab2", "spot")}


# --- determinism and shape --------------------------------------------------------------------

@pytest.mark.slow  # three terrains generated and two runs simulated again (about 1.2 s of CPU)
def test_same_seed_is_bit_identical_and_other_seeds_differ(terrain, runs):
    again = generate_terrain(7)
    for name in ("elevation", "a", "b"):
        assert np.array_equal(terrain.map.layer(name), again.map.layer(name))
    for name in ("softness", "vegetation", "friction", "area_id"):
        assert np.array_equal(getattr(terrain, name), getattr(again, name))
    for robot, run in runs.items():
        first, second = arrays_of(run), arrays_of(simulate_run(again, robot, 7))
        assert first.keys() == second.keys()
        for key in first:
            assert np.array_equal(first[key], second[key], equal_nan=True), f"{robot} {key} differs for the same seed"
    assert not np.array_equal(generate_terrain(8).map.layer("elevation"), terrain.map.layer("elevation"))
    other = simulate_run(terrain, "scarab2", 8)
    assert not np.array_equal(other.trajectory.x, runs["scarab2"].trajectory.x)


@pytest.mark.slow  # six simulated runs on their terrains (about 0.6 s of CPU)
def test_simulate_runs_is_deterministic_and_seeds_share_no_terrain():
    first = simulate_runs("spot", 2, 3, areas=["hall", "stones"], size_m=10)
    second = simulate_runs("spot", 2, 3, areas=["hall", "stones"], size_m=10)
    for a, b in zip(first, second):
        assert a.source == b.source
        assert np.array_equal(a.map.layer("elevation"), b.map.layer("elevation"))
        assert np.array_equal(a.costs["angle"], b.costs["angle"])
    shifted = simulate_runs("spot", 2, 4, areas=["hall", "stones"], size_m=10)
    sources = {run.source for run in first}
    assert not sources & {run.source for run in shifted}
    assert first[0].source != first[1].source


def test_runs_have_the_robots_channels_feet_costs_and_pose_rate(runs):
    for robot, run in runs.items():
        profile = get_robot(robot)
        n = len(run.trajectory)
        assert n >= 600
        assert np.allclose(np.diff(run.trajectory.t), 1.0 / POSE_RATE_HZ)
        assert tuple(run.map.channels) == profile.channels
        assert set(run.costs) == {*profile.cost_methods, "traversable"}
        assert run.trajectory.feet.shape == (n, len(get_body(robot).foot_names), 3)
        assert run.map.resolution == pytest.approx(0.075)
        assert run.map.shape == (267, 267)
        assert run.source.startswith("sim:seed=7;")
        listed = run.area.split(",")
        assert listed and all(name in AREA_NAMES for name in listed)
        floor = adjust(1.0)      # a raw cost of 1 (easy terrain) after Eq. 9
        for method in profile.cost_methods:
            values = run.costs[method]
            assert np.all(np.isfinite(values)) and np.all(values >= floor - 1e-12) and np.all(values < C_MAX)
        label = run.costs["traversable"]        # 1 not traversable, 0 traversable, NaN unlabelled
        assert set(np.unique(label[np.isfinite(label)])) <= {0.0, 1.0} and np.isfinite(label).mean() > 0.5


def test_paths_stay_on_the_map_and_cover_several_areas(terrain, runs):
    width, height = terrain.map.size_m
    for run in runs.values():
        x, y = run.trajectory.x, run.trajectory.y
        assert x.min() > 0 and y.min() > 0 and x.max() < width and y.max() < height
    spot = runs["spot"]
    visited = set(terrain.areas_at(*terrain.map.world_to_cell(spot.trajectory.x, spot.trajectory.y)))
    assert len(visited) >= 2
    # Human-like: the heading wanders smoothly, with no jumps between poses.
    yaw_rate = np.abs(np.angle(np.exp(1j * np.diff(spot.trajectory.yaw)))) * POSE_RATE_HZ
    assert np.percentile(yaw_rate, 99) <= get_body("spot").turn_rate + 0.1
    assert np.ptp(np.unwrap(spot.trajectory.yaw)) > np.pi / 2


@pytest.mark.slow  # two terrains' stuck masks
def test_boulders_are_opt_in_and_stop_spot():
    """The opt-in boulder field appears only when named, and Spot, which no default area stops,
    is stuck on it (its rocks stand above Spot's highest climbable obstacle)."""
    from costmodel.sim import stuck_mask
    from costmodel.sim.areas import ALL_AREA_NAMES

    assert "boulders" not in AREA_NAMES and ALL_AREA_NAMES[:len(AREA_NAMES)] == AREA_NAMES
    default = generate_terrain(3, size_m=8.0)
    assert ALL_AREA_NAMES.index("boulders") not in np.unique(default.area_id)
    assert not stuck_mask(default, "spot", 4).any()
    field = generate_terrain(3, areas=["hall", "boulders"], size_m=8.0)
    on_boulders = field.area_id == ALL_AREA_NAMES.index("boulders")
    stuck = stuck_mask(field, "spot", 4).any(axis=0)
    assert on_boulders.any() and stuck[on_boulders].mean() > 0.1


def test_area_restriction_and_all_areas_by_default():
    restricted = generate_terrain(1, areas=["hall", "grass"])
    assert set(np.unique(restricted.area_id)) == {AREA_NAMES.index("hall"), AREA_NAMES.index("grass")}
    assert set(np.unique(generate_terrain(1).area_id)) == set(range(len(AREA_NAMES)))
    with pytest.raises(TerrexError, match="unknown area 'lava'"):
        generate_terrain(1, areas=["lava"])
    with pytest.raises(TerrexError, match="not simulated"):
        simulate_run(restricted, "pioneer3at", 1)


@pytest.mark.slow  # three simulated runs timed (about 0.5 s of CPU)
def test_one_run_takes_well_under_a_second():
    simulate_runs("scarab2", 1, 0)       # warm caches and imports
    for robot in ("scarab2", "spot"):
        start = time.perf_counter()
        simulate_runs(robot, 1, 1)        # terrain generation included
        assert time.perf_counter() - start < loaded_limit(1.0)


# --- sensors ----------------------------------------------------------------------------------

def test_sensors_see_the_grass_top_and_add_noise():
    grass = generate_terrain(2, areas=["grass"], size_m=10)
    run = simulate_run(grass, "scarab2", 2)
    observed_minus_ground = run.map.layer("elevation") - grass.ground
    assert abs(np.mean(observed_minus_ground - grass.vegetation)) < 0.005
    assert 0.002 < np.std(observed_minus_ground - grass.vegetation) < 0.05
    assert np.median(grass.map.layer("a")) < -10      # green in Lab
    assert not np.array_equal(run.map.layer("a"), grass.map.layer("a"))


# --- physics ----------------------------------------------------------------------------------

def test_easy_terrain_costs_about_one(runs):
    hall = simulate_run(generate_terrain(4, areas=["hall"], size_m=10), "scarab2", 4)
    assert np.mean(hall.costs["velocity"]) < 1.15
    assert np.mean(hall.costs["slope"]) < 2.0
    spot = simulate_run(generate_terrain(4, areas=["hall"], size_m=10), "spot", 4)
    assert np.mean(spot.costs["angle"]) < 1.05


def test_vegetation_and_steps_matter_relative_to_body_size():
    flat = np.zeros((80, 80))
    tall_grass = {robot: terrain_response(uniform_terrain(flat, vegetation=0.25), get_body(robot))
                  for robot in ("scarab2", "spot")}
    assert tall_grass["scarab2"].speed_factor(3.0, 3.0, 0.0) == 0.0       # stuck
    assert tall_grass["spot"].speed_factor(3.0, 3.0, 0.0) > 0.9           # barely slowed
    sand = {robot: terrain_response(uniform_terrain(flat, softness=0.7), get_body(robot))
            for robot in ("scarab2", "spot")}
    assert sand["scarab2"].speed_factor(3.0, 3.0, 0.0) < sand["spot"].speed_factor(3.0, 3.0, 0.0) < 1.0
    step = np.where(np.arange(80)[None, :] >= 40, 0.10, 0.0).repeat(80, axis=0)   # 10 cm, at x = 3 m
    at_edge = {robot: terrain_response(uniform_terrain(step), get_body(robot)).speed_factor(
        3.0 - get_body(robot).front, 3.0, 0.0) for robot in ("scarab2", "spot")}
    assert at_edge["scarab2"] < 0.3 and at_edge["spot"] > 0.5 and at_edge["scarab2"] < 0.5 * at_edge["spot"]


def test_the_speed_factor_is_the_product_of_its_parts_where_the_legs_step():
    response = terrain_response(generate_terrain(3, areas=["steps", "grass"], size_m=6.0), get_body("scarab2"))
    rng = np.random.default_rng(0)
    x, y, yaw = rng.uniform(0.5, 5.5, 2000), rng.uniform(0.5, 5.5, 2000), rng.uniform(-np.pi, np.pi, 2000)
    parts = response.factor_parts(x, y, yaw)
    product = parts["ground"] * parts["climb"] * parts["traction"]
    factors = response.speed_factors(x, y, yaw)
    np.testing.assert_array_equal(factors, np.where(product >= STUCK_FACTOR, product, 0.0))
    # free running and stalls both occur, and every part is a fraction of the commanded speed
    assert (factors > 0).any() and (factors == 0).any()
    assert all(((part >= 0) & (part <= 1)).all() for part in parts.values())
    # the parts are read at the leading legs' cell, and one pose's factor is the many poses' one
    rows, cols = response.front_cells(x, y, yaw)
    np.testing.assert_array_equal(parts["ground"], response.ground_factor[rows, cols])
    assert [response.speed_factor(x[k], y[k], yaw[k]) for k in range(50)] == list(factors[:50])


@pytest.mark.slow  # 38 simulated runs for a paired test at p < 0.01
def test_grass_and_sand_slow_scarab2_far_more_than_spot():
    def mean_velocity_cost(robot: str, area: str, n: int) -> np.ndarray:
        # The same seed gives both robots the same terrains: the comparison is paired.
        return np.array([compute_costs(run.trajectory, ["velocity"])["velocity"].mean()
                         for run in simulate_runs(robot, n, 11, areas=[area], size_m=12)])

    hall = {robot: mean_velocity_cost(robot, "hall", 3).mean() for robot in ("scarab2", "spot")}
    for area in ("grass", "chiffon"):
        excess = {robot: mean_velocity_cost(robot, area, 8) - hall[robot] for robot in ("scarab2", "spot")}
        assert stats.ttest_rel(excess["scarab2"], excess["spot"], alternative="greater").pvalue < 0.01
        assert excess["scarab2"].mean() > 2.0 * excess["spot"].mean()
        assert excess["spot"].mean() < 0.5


def test_tilt_follows_the_slope_under_the_robot():
    slope = generate_terrain(5, areas=["slope"], size_m=12)
    for robot in ("scarab2", "spot"):
        run = simulate_run(slope, robot, 5)
        body = get_body(robot)
        ground = ndimage.gaussian_filter(slope.ground.astype(np.float64), body.footprint_radius / 0.075 / 2)
        gy, gx = np.gradient(ground, 0.075)
        rows, cols = slope.map.world_to_cell(run.trajectory.x, run.trajectory.y)
        terrain_tilt = np.degrees(np.arctan(np.hypot(gx[rows, cols], gy[rows, cols])))
        body_tilt = tilt_deg(run.trajectory.roll, run.trajectory.pitch)
        assert np.corrcoef(terrain_tilt, body_tilt)[0, 1] > 0.8
        assert np.median(np.abs(terrain_tilt - body_tilt)) < 2.0
        # Nose up when driving uphill.
        yaw = run.trajectory.yaw
        uphill = gx[rows, cols] * np.cos(yaw) + gy[rows, cols] * np.sin(yaw)
        assert np.corrcoef(-np.degrees(np.arctan(uphill)), np.degrees(run.trajectory.pitch))[0, 1] > 0.8


# --- CLI --------------------------------------------------------------------------------------

def test_cli_writes_run_files_that_read_back(tmp_path, capsys):
    assert main(["simulate", "--robot", "scarab2", "--runs", "2", "--seed", "3", "--out", str(tmp_path),
                 "--areas", "hall,grass", "--size-m", "10"]) == 0
    files = sorted(tmp_path.glob("*.h5"))
    assert len(files) == 2
    expected = simulate_runs("scarab2", 2, 3, areas=["hall", "grass"], size_m=10)
    for path, run in zip(files, expected):
        back = read_run(path)
        assert back.robot == "scarab2" and back.source == run.source and back.area == run.area
        assert len(back.trajectory) >= 600
        assert back.map.channels == ["elevation", "a", "b"]
        assert np.array_equal(back.costs["velocity"], run.costs["velocity"])
        assert np.array_equal(back.map.layer("a"), run.map.layer("a"))
    assert "wrote 2 run file(s)" in capsys.readouterr().out


@pytest.mark.parametrize("args, message", [
    (["--robot", "rover"], "robot 'rover' is not simulated"),
    (["--robot", "pioneer3at"], "robot 'pioneer3at' is not simulated"),
    (["--robot", "spot", "--areas", "hall,lava"], "unknown area 'lava'"),
    (["--robot", "spot", "--runs", "0"], "number of runs must be a positive integer"),
    (["--robot", "spot", "--size-m", "2"], "map size must be between"),
    (["--robot", "spot", "--seed", "-1"], "seed must be a non-negative integer"),
])
def test_cli_bad_input_gives_one_clear_error_line(tmp_path, capsys, args, message):
    assert main(["simulate", *args, "--out", str(tmp_path)]) == 1
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith("terrex: error: ") and message in err[0]
    assert not list(tmp_path.iterdir())


@pytest.mark.slow  # the demo simulates terrains per area and robot
def test_demo_writes_pngs_and_run_files(tmp_path, capsys, monkeypatch):
    # the command's files, not its statistics, are tested: 2 single-area terrains per area and
    # robot instead of the command's 6 (the fewest a standard error needs; the test took 191 s
    # of the whole suite beside two busy loops with 6)
    monkeypatch.setattr(demo, "write_demo", functools.partial(demo.write_demo, terrains=2))
    assert main(["demo", "--out", str(tmp_path)]) == 0
    printed = capsys.readouterr().out
    for name in ("sim_map.png", "sim_area_costs.png", "sim_area_costs.json", "sim_scarab2.h5", "sim_spot.h5"):
        assert (tmp_path / name).stat().st_size > 0
        assert name in printed
    assert read_run(tmp_path / "sim_spot.h5").robot == "spot"
