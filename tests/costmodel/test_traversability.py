"""The traversability label of any run (costmodel.core.traversability) and the Pioneer's paper label."""

import numpy as np
import pytest

from costmodel.core.run import Trajectory
from costmodel.core.traversability import (ADVANCE_SHARE, TRAVERSABLE, LabelRule, label_rule, traversable_labels,
                                           with_label)
from costmodel.datasets.pioneer_labels import LABEL_ADVANCE_M, paper_labels
from tests.testkit.data import shared_data
from tests.testkit.simulated import sim_run


def straight(speed: np.ndarray, v_cmd: np.ndarray, yaw: float = 0.3, rate: float = 10.0) -> Trajectory:
    """Poses at ``rate`` Hz moving along ``yaw`` at ``speed`` m/s (per pose)."""
    t = np.arange(speed.size) / rate
    s = np.concatenate([[0.0], np.cumsum(speed[:-1]) / rate])
    zeros = np.zeros(speed.size)
    return Trajectory(t=t, x=s * np.cos(yaw), y=s * np.sin(yaw), z=zeros, roll=zeros, pitch=zeros,
                      yaw=np.full(speed.size, yaw), v_cmd=v_cmd)


def test_label_marks_where_the_robot_stops_moving_along_its_heading():
    speed = np.r_[np.full(50, 0.2), np.zeros(50), np.full(50, 0.2)]   # 5 s moving, 5 s stuck, 5 s moving
    labels = traversable_labels(straight(speed, np.full(150, 0.2)), LabelRule(1.5, 0.10))
    assert np.all(labels[:30] == 0)          # 0.3 m ahead within 1.5 s
    assert np.all(labels[50:85] == 1)        # stuck: no advance within the next 1.5 s
    assert np.all(labels[100:135] == 0)
    assert np.isnan(labels[136:]).all()      # fewer than 1.5 s of run ahead: unlabelled
    # a boundary pose: 1.0 s of motion left within the horizon gives 0.2 m ≥ 0.10 m
    assert labels[40] == 0 and labels[47] == 1


def test_no_command_or_moving_backwards():
    speed = np.full(60, 0.2)
    v_cmd = np.r_[np.zeros(20), np.full(40, 0.2)]
    labels = traversable_labels(straight(speed, v_cmd), LabelRule(1.5, 0.10))
    assert np.isnan(labels[:20]).all() and np.all(labels[20:40] == 0)
    backwards = traversable_labels(straight(-speed, np.full(60, 0.2)), LabelRule(1.5, 0.10))
    assert np.all(backwards[:40] == 1)       # moving, but not along the heading


def test_default_rule_scales_with_the_commanded_speed():
    assert label_rule("pioneer3at") == LabelRule(1.5, LABEL_ADVANCE_M)
    assert label_rule("scarab2").advance_m is None and ADVANCE_SHARE == pytest.approx(0.10 / 0.225)
    assert label_rule("spot") == label_rule("scarab2") == label_rule("a-custom-robot") == LabelRule(1.5, None, ADVANCE_SHARE)
    # at 0.5 m/s commanded the default asks 0.44 · 0.75 m = 0.33 m in 1.5 s: 0.2 m/s (0.3 m) is not enough
    labels = traversable_labels(straight(np.full(40, 0.2), np.full(40, 0.5)), label_rule("spot"))
    assert np.all(labels[:25] == 1)
    labels = traversable_labels(straight(np.full(40, 0.2), np.full(40, 0.2)), label_rule("spot"))
    assert np.all(labels[:25] == 0)


def test_a_rule_may_ask_another_share_of_the_commanded_distance():
    # commanded 0.2 m/s, made 0.05 m/s: 0.10 m in 2 s, a quarter of the 0.4 m asked; the paper's share
    # (0.44) calls it not traversable, a share of 0.20 traversable: a slowdown, not stuck
    slow = straight(np.full(60, 0.05), np.full(60, 0.2))
    assert np.all(traversable_labels(slow, LabelRule(2.0, None, ADVANCE_SHARE))[:30] == 1)
    assert np.all(traversable_labels(slow, LabelRule(2.0, None, 0.20))[:30] == 0)
    stopped = straight(np.full(60, 0.02), np.full(60, 0.2))
    assert np.all(traversable_labels(stopped, LabelRule(2.0, None, 0.20))[:30] == 1)


def test_simulated_runs_store_the_label_beside_the_costs():
    run = sim_run("scarab2", seed=3, duration_s=20.0)
    label = run.cost(TRAVERSABLE)
    assert set(np.unique(label[np.isfinite(label)])) <= {0.0, 1.0}
    np.testing.assert_array_equal(label, traversable_labels(run.trajectory, label_rule("scarab2")))
    bare = type(run)(robot=run.robot, area=run.area, source=run.source, map=run.map, trajectory=run.trajectory,
                     costs={"velocity": run.cost("velocity")}, c_max=run.c_max)
    np.testing.assert_array_equal(with_label(bare).cost(TRAVERSABLE), label)


def test_paper_rule_and_imported_pioneer_runs(tmp_path):
    data = shared_data("chavez2018")
    from costmodel.datasets.pioneer import import_pioneer, pose_labels, read_run_csv
    from costmodel.io.h5files import read_run

    [path] = import_pioneer(data, tmp_path, pattern="custom1_training_1.csv", progress=False)
    run = read_run(path)
    stored = run.cost(TRAVERSABLE)
    paper = pose_labels(run, data)
    np.testing.assert_array_equal(np.isnan(stored), np.isnan(paper))
    np.testing.assert_array_equal(stored[np.isfinite(stored)], 1.0 - paper[np.isfinite(paper)])
    columns = read_run_csv(data / "runs" / "custom1_training_1.csv")
    rows = paper_labels(columns)
    assert np.isfinite(rows).sum() > 100
