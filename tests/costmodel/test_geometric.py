"""builtin:geometric: costs from slope, step and roughness against the robot's limits; heading-aware
for an elongated robot; unknown cells; the model interface; the CLI."""

from __future__ import annotations

import json
import time

import numpy as np
import pytest

from app.cli.main import main
from costmodel.core.costs import C_MAX
from costmodel.model.costmaps import planning_costmap, resolve_model
from costmodel.core.errors import ModelError, TerrexError
from costmodel.model.geometric import GEOMETRIC, LIMITS, GeometricModel, builtin_model, is_builtin
from costmodel.io.h5files import write_map
from costmodel.core.terrain_map import TerrainMap
from tests.testkit.timing import loaded_limit

RES = 0.075


def terrain(elevation: np.ndarray) -> TerrainMap:
    return TerrainMap({"elevation": np.asarray(elevation, dtype=np.float32)}, resolution=RES)


def ramp(size: int, slope_deg: float) -> np.ndarray:
    return np.tile(np.tan(np.radians(slope_deg)) * RES * np.arange(size), (size, 1))


def test_level_ground_costs_one_and_a_slope_its_share_of_the_limit():
    level = GeometricModel("scarab2").costmap(terrain(np.zeros((60, 60))))
    assert level[10:-10, 10:-10] == pytest.approx(1.0)
    costs = GeometricModel("scarab2").costmap(terrain(ramp(60, 15.0)))
    # 15° of scarab2's 30°, no step, no roughness: 1 + 9 · (0.5 + 0 + 0) / 3
    assert costs[10:-10, 10:-10] == pytest.approx(1.0 + 9.0 * 0.5 / 3.0, abs=1e-3)
    assert np.all(GeometricModel("pioneer3at").costmap(terrain(ramp(60, 21.0)))[10:-10, 10:-10] == C_MAX)


def test_a_step_counts_against_each_robot_s_own_limit():
    ground = np.zeros((60, 60))
    ground[:, 30:] = 0.2                                         # a 20 cm step along a column
    scarab = GeometricModel("scarab2").costmap(terrain(ground))
    spot = GeometricModel("spot").costmap(terrain(ground))
    assert scarab[30, 30] == C_MAX and scarab[30, 5] == pytest.approx(1.0)   # over scarab2's 0.14 m
    assert 1.5 < spot[30, 30] < C_MAX                                         # under spot's 0.30 m


def test_an_elongated_robot_is_heading_aware():
    ground = np.zeros((80, 80))
    ground[40, :] = 0.1                                          # a 10 cm bar along x (one row)
    model = GeometricModel("spot")
    costs = model.costmap(terrain(ground), heading="all")
    assert model.headings == 16 and costs.shape == (16, 80, 80)
    beside = (47, 40)                                            # 0.525 m from the bar, in y
    along, across = costs[0][beside], costs[4][beside]           # heading +x vs +y
    assert along == pytest.approx(1.0, abs=0.05) and across > along + 0.5
    assert np.array_equal(costs[8], costs[0], equal_nan=True)    # the same body both ways round
    assert np.array_equal(model.costmap(terrain(ground)), np.fmin.reduce(costs, axis=0), equal_nan=True)
    assert np.array_equal(model.costmap(terrain(ground), heading=4), costs[4], equal_nan=True)
    assert GeometricModel("scarab2").headings is None            # round: one costmap for all headings


def test_unknown_cells_and_footprints_are_nan():
    ground = np.zeros((60, 60))
    ground[20, 20] = np.nan                                      # one unknown cell: only it is NaN
    ground[40:, 40:] = np.nan                                    # a large unknown block
    costs = GeometricModel("scarab2").costmap(terrain(ground))
    assert np.isnan(costs[20, 20]) and np.isfinite(costs[20, 21]) and costs[20, 22] == pytest.approx(1.0)
    assert np.isnan(costs[45, 45]) and np.isnan(costs[39, 42])   # 28 of its 81 footprint cells unknown
    assert np.isfinite(costs[39, 39])                            # 16 of 81: still scored
    assert np.isnan(costs[0, 0])                                 # most of its footprint is off the map


def test_model_interface_and_errors():
    model = GeometricModel("spot")
    assert (model.name, model.robot, model.channels, model.window, model.resolution, model.cost_method) == \
        (GEOMETRIC, "spot", ["elevation"], 16, RES, "angle")
    card = model.card
    assert card["trained"] is False and card["limits"]["max_step_m"] == LIMITS["spot"].max_step_m
    with pytest.raises(ModelError, match="needs an 'elevation' layer"):
        model.costmap(TerrainMap({"a": np.zeros((8, 8))}, resolution=RES))
    with pytest.raises(ModelError, match="map resolution 0.1 m does not fit"):
        model.costmap(TerrainMap({"elevation": np.zeros((8, 8))}, resolution=0.1))
    with pytest.raises(ModelError, match="no 'sigma' layer"):
        model.costmap(terrain(np.zeros((8, 8))), layer="sigma")
    with pytest.raises(ModelError, match="heading must be 'min', 'all' or a bin index 0..15"):
        model.costmap(terrain(np.zeros((20, 20))), heading=16)
    with pytest.raises(ModelError, match="no 'velocity' cost"):
        GeometricModel("spot", cost="velocity")
    assert is_builtin(GEOMETRIC) and not is_builtin("spot-angle")
    with pytest.raises(ModelError, match="unknown built-in model 'builtin:magic'"):
        builtin_model("builtin:magic", "spot")
    with pytest.raises(TerrexError, match="name it"):
        resolve_model(GEOMETRIC)
    costs = planning_costmap(resolve_model(GEOMETRIC, "spot"), terrain(np.zeros((20, 20))))
    assert costs.mean.shape == (16, 20, 20) and costs.sigma is None


def test_limits_of_simulated_robots_agree_with_their_bodies():
    from costmodel.sim import get_body

    assert LIMITS["scarab2"].max_step_m == get_body("scarab2").max_obstacle
    assert LIMITS["spot"].max_step_m <= get_body("spot").max_obstacle   # the maker's figure, not more


@pytest.mark.slow  # a 1024² costmap, timed (about 1 s)
def test_a_1024_map_is_scored_fast():
    rng = np.random.default_rng(0)
    ground = terrain(rng.normal(0.0, 0.01, (1024, 1024)))
    for robot in ("scarab2", "spot"):
        model = GeometricModel(robot)
        began = time.perf_counter()
        model.costmap(ground)
        # well under a second unloaded (bench/paths.py records it); generous for a shared CI machine,
        # and scaled by the load per core as the suite's other bounds (9.6 s at load ~18)
        assert time.perf_counter() - began < loaded_limit(4.0)


def test_sim_terrain_costs_more_on_steps_and_stones_than_on_the_hall():
    from costmodel.sim import generate_terrain

    world = generate_terrain(2, areas=["hall", "stones", "steps"], size_m=20)
    costs = GeometricModel("scarab2").costmap(world.map)
    names = list(world.area_names)
    by_area = {name: np.nanmean(costs[world.area_id == names.index(name)]) for name in ("hall", "stones", "steps")}
    assert by_area["hall"] < 1.5 < min(by_area["stones"], by_area["steps"])


def test_cli_costmap_and_plan_with_builtin_geometric(tmp_path, capsys):
    ground = np.zeros((40, 60), dtype=np.float32)
    ground[:30, 30] = 0.5                                        # a wall with a gap at the top
    map_file = write_map(tmp_path / "map.h5", terrain(ground))
    out = tmp_path / "cost.npy"
    assert main(["costmap", "--model", GEOMETRIC, "--robot", "spot", "--map", str(map_file), "--out", str(out)]) == 0
    summary = json.loads(capsys.readouterr().out)
    assert summary["shape"] == [40, 60] and np.load(out).shape == (40, 60)
    assert main(["plan", "--map", str(map_file), "--model", GEOMETRIC, "--robot", "spot", "--start", "10,10",
                 "--goal", "10,50", "--objective", "cost_distance", "--unknown-cost", "10", "--json"]) == 0
    result = json.loads(capsys.readouterr().out)
    assert result["found"] and result["headings"] == 16 and result["model"] == GEOMETRIC
    assert max(row for row, _ in result["cells"]) >= 30                      # around the wall
    assert main(["plan", "--map", str(map_file), "--model", GEOMETRIC, "--robot", "spot", "--start", "10,10",
                 "--goal", "10,50", "--risk", "1"]) == 1
    assert "needs σ" in capsys.readouterr().err
    assert main(["costmap", "--model", GEOMETRIC, "--map", str(map_file), "--out", str(out)]) == 1
    assert "name it" in capsys.readouterr().err
