"""Robot profiles travel as values: a custom robot is an argument of training and transfer, never
registered in the process, so an ensemble of a custom robot trains its members in worker
processes (as a service job does) and gives the same model as one after another."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

import costmodel
from costmodel.core.robots import ROBOTS, get_robot, robot_profile
from costmodel.io.profiles import profile_from_dict
from costmodel.learn.ensembles import train_ensemble
from costmodel.sim import simulate_runs

ROVER = {"kind": "wheeled", "channels": ["elevation"], "cost_methods": ["velocity"], "footprint": [0.5, 0.4]}


@pytest.fixture(scope="module")
def rover_runs():
    return [dataclasses.replace(run, robot="rover", costs={"velocity": run.costs["velocity"]})
            for run in simulate_runs("scarab2", 3, 7, size_m=6.0)]


def test_a_custom_robot_is_known_only_where_it_is_passed():
    rover = profile_from_dict("rover", ROVER)
    assert robot_profile(rover) is rover and robot_profile("spot") is ROBOTS["spot"]
    with pytest.raises(costmodel.TerrexError, match="unknown robot 'rover'"):
        get_robot("rover")


def test_an_ensemble_of_a_custom_robot_trains_in_worker_processes(rover_runs):
    rover = profile_from_dict("rover", ROVER)
    options = dict(robot=rover, cost="velocity", epochs=1, seed=0, patience=None)
    seen = []
    parallel = train_ensemble(rover_runs, members=2, workers=2, progress=seen.append, **options)
    inline = train_ensemble(rover_runs, members=2, workers=1, **options)
    assert parallel.robot == "rover" and parallel.window == rover.window and parallel.members == 2
    assert parallel.card["weights_sha256"] == inline.card["weights_sha256"]
    assert sorted({entry["member"] for entry in seen}) == [0, 1]
    with pytest.raises(costmodel.TerrexError, match="unknown robot 'rover'"):
        costmodel.train(rover_runs, robot="rover", cost="velocity", epochs=1)   # by name: not registered


def test_transfer_takes_the_profile_too(rover_runs):
    rover = profile_from_dict("rover", ROVER)
    teacher = costmodel.train(rover_runs, robot=rover, cost="velocity", epochs=1, seed=0)
    student = costmodel.transfer(teacher, rover_runs, robot=rover, cost="velocity", frozen=4, epochs=1, seed=0)
    assert student.robot == "rover" and np.isfinite(student.card["metrics"]["train"]["rmse"])
