"""`planner.options.PlanOptions`, written once: `planner.plan` takes it, and `terrex plan`'s flags
and the request schema's option fields are derived from its fields (a new field appears in both)."""

from __future__ import annotations

import argparse
import dataclasses

import numpy as np
import pydantic
import pytest

import planner
from app.cli.plan_cmd import add_option, plan_options
from app.service.plan_answers import query_of
from app.service.schemas import PlanIn
from planner.options import PlanOptions, option_specs


def test_plan_takes_the_options_or_their_fields():
    costs = np.random.default_rng(0).uniform(1, 5, (20, 20))
    options = PlanOptions(objective="cost_distance", connectivity=4)
    by_options = planner.plan(costs, (0, 0), (19, 19), options=options)
    by_fields = planner.plan(costs, (0, 0), (19, 19), objective="cost_distance", connectivity=4)
    assert by_options.cost == by_fields.cost and by_options.objective == "cost_distance"
    assert planner.plan(costs, (0, 0), (19, 19), options=options, connectivity=8).cost < by_options.cost


@pytest.mark.parametrize("bad, message", [({"connectivity": 6}, "connectivity must be 4 or 8"),
                                          ({"time_limit": -1.0}, "time_limit must be positive"),
                                          ({"seed": -2}, "seed must be a non-negative integer"),
                                          ({"seed": 1.5}, "seed must be a non-negative integer")])
def test_bad_options_are_planning_errors(bad, message):
    with pytest.raises(planner.PlanningError, match=message):
        PlanOptions(**bad)


@pytest.mark.parametrize("bad, message", [({"connectivity": 6}, "connectivity must be 4 or 8"),
                                          ({"seed": [1]}, "seed must be a non-negative integer")])
def test_bad_option_fields_of_a_plan_are_refused_every_time(bad, message):
    # plan() keeps the options a set of fields made (an LRU cache): a refusal is not kept
    for _ in range(2):
        with pytest.raises(planner.PlanningError, match=message):
            planner.plan(np.ones((3, 3)), (0, 0), (2, 2), **bad)


def test_option_fields_equal_in_value_but_not_in_type_make_their_own_options():
    from planner.planning import _with_fields

    assert type(_with_fields(PlanOptions(), {"connectivity": 8.0}).connectivity) is float
    assert type(_with_fields(PlanOptions(), {"connectivity": 8}).connectivity) is int  # 8 == 8.0: not the kept one
    assert _with_fields(PlanOptions(), {"seed": 1, "objective": "cost_distance"}) == PlanOptions(
        seed=1, objective="cost_distance")


def parser() -> argparse.ArgumentParser:
    made = argparse.ArgumentParser()
    for spec in option_specs():
        add_option(made, spec)
    return made


def test_every_option_is_a_cli_flag_and_a_request_field():
    names = [field.name for field in dataclasses.fields(PlanOptions)]
    assert [spec.name for spec in option_specs()] == names
    assert plan_options(parser().parse_args([])) == PlanOptions()
    assert set(names) <= set(PlanIn.model_fields)
    for spec in option_specs():
        assert PlanIn.model_fields[spec.name].default == spec.default
        assert PlanIn.model_fields[spec.name].description == spec.help


def test_the_flags_and_the_request_give_the_same_options():
    args = parser().parse_args(["--method", "dijkstra", "--objective", "cost_distance", "--connectivity", "4",
                                "--no-corner-cutting", "--unknown-cost", "7", "--lethal", "9",
                                "--time-limit", "2", "--seed", "3", "--risk", "0.5"])
    body = PlanIn.model_validate({"map_id": "0" * 64, "robot": "scarab2", "start": {"x": 0, "y": 0},
                                  "goal": {"x": 1, "y": 1}, "method": "dijkstra", "objective": "cost_distance",
                                  "connectivity": 4, "corner_cutting": False, "unknown_cost": 7, "lethal": 9,
                                  "time_limit": 2, "seed": 3, "risk": 0.5})
    assert plan_options(args) == query_of(body).options == PlanOptions(
        method="dijkstra", objective="cost_distance", connectivity=4, corner_cutting=False, unknown_cost=7.0,
        lethal=9.0, time_limit=2.0, seed=3, risk=0.5)
    with pytest.raises(SystemExit):
        parser().parse_args(["--connectivity", "6"])


@pytest.mark.parametrize("bad", [{"connectivity": 6}, {"unknown_cost": 0}, {"time_limit": 61}, {"seed": -1},
                                 {"risk": -1}, {"objective": "shortest"}, {"method": "x" * 65}])
def test_the_request_refuses_what_the_options_and_the_service_do_not_allow(bad):
    with pytest.raises(pydantic.ValidationError):
        PlanIn.model_validate({"costmap_id": "0" * 64, "start": {"x": 0, "y": 0}, "goal": {"x": 1, "y": 1}, **bad})


def test_a_kept_prepared_grid_plans_as_plan_does():
    from planner.grid_cache import GridCache
    from planner.planning import plan_prepared, prepared

    rng = np.random.default_rng(3)
    costs = rng.uniform(1, 5, (8, 30, 30))
    p_stuck = rng.uniform(0, 0.5, costs.shape)
    options = PlanOptions(p_max=0.4, failure_cost=2.0, unknown_cost=3.0)
    cache = GridCache(max_bytes=costs.size * 8)   # room for one oriented table of 8 directions
    made = []

    def make():
        made.append(1)
        return prepared(costs, p_stuck=p_stuck, options=options)

    for start in ((0, 0), (29, 0), (5, 20)):
        grid = cache.get("costmap", make)
        kept = plan_prepared(grid, start, (29, 29), options)
        fresh = planner.plan(costs, start, (29, 29), p_stuck=p_stuck, options=options)
        assert kept.cost == fresh.cost and kept.p_through == fresh.p_through
        np.testing.assert_array_equal(kept.cells, fresh.cells)
    assert len(made) == 1 and len(cache) == 1
    cache.get("another", make)   # over the bound: the older grid goes
    assert len(cache) == 1 and len(made) == 2


def test_a_prepared_grid_reads_the_callers_costmap_in_place():
    # the documented reason a kept grid must be prepared again after its costmap changes
    from planner.planning import plan_prepared, prepared

    costs = np.ones((20, 20), dtype=np.float32)
    grid = prepared(costs)
    assert np.shares_memory(grid.cost, costs) and grid.min_cost == 1.0
    assert plan_prepared(grid, (0, 0), (19, 19), PlanOptions()).cost == 20.0
    costs[5:15, 5:15] = 3.0   # the grid sees the new costs, but its cost summary is the old one's
    assert plan_prepared(grid, (0, 0), (19, 19), PlanOptions()).cost == planner.plan(costs, (0, 0), (19, 19)).cost
    costs[:] = 0.5            # below the c_min the grid was prepared with: only prepare sees it
    assert prepared(costs).min_cost == 0.5 and grid.min_cost == 1.0
