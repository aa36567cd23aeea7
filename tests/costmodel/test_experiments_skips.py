"""A training whose fit runs give the model no usable sample (every window off the map) is skipped
and counted, never fatal: in a protocol's tasks (``costmodel.experiments.tasks``), its cases and
tables, and in ``costmodel.transfer``'s automatic choice (a further fold left out)."""

from __future__ import annotations

import dataclasses
import json
from pathlib import Path

import numpy as np
import pytest
from tests.testkit.synthetic import synthetic_run

from costmodel.core.run import Run
from costmodel.experiments.outcomes import Outcome, Skip, skip_of
from costmodel.experiments.protocols import ModelSpec, Row, get_protocol
from costmodel.experiments.tables import beside_lines, summary, write_table_md
from costmodel.experiments.tasks import SKIPPED, cached_result, execute, make_spec, task_key
from costmodel.experiments.training_plan import Case
from costmodel.io.h5files import write_run
from costmodel.learn.transfer import Selection, make_student
from costmodel.learn.transfer.api import usable_folds

SPEC = ModelSpec("scarab2", "velocity", ("elevation",), 8)


def at_the_border(run: Run) -> Run:
    """``run`` driven along the map's first column: every 8-cell window leaves the map."""
    trajectory = dataclasses.replace(run.trajectory, x=np.full_like(run.trajectory.x, 0.01))
    return dataclasses.replace(run, trajectory=trajectory, source=f"{run.source}#border")


def test_transfer_leaves_out_a_further_fold_without_usable_samples():
    good, other = synthetic_run(1, poses=120), synthetic_run(2, poses=120)
    student = make_student(None, [good], robot="scarab2", cost="velocity", channels=["elevation"], epochs=1,
                           seed=0, options={"window": 8})
    splits = [([good], [other], "fold 0"), ([at_the_border(good)], [other], "fold 1"), ([other], [good], "fold 2")]
    kept, skipped = usable_folds(student, splits)
    assert [how for *_, how in kept] == ["fold 0", "fold 2"]
    assert list(skipped) == [1] and skipped[1].startswith("no usable training samples in 1 student run(s)")
    assert "'off_map': 120" in skipped[1]
    # fold 0 is the returned model's: kept whatever it holds (its training says why it cannot run)
    assert usable_folds(student, splits[1:])[1] == {}


def test_a_direct_heading_aware_students_samples_are_its_trainings():
    from costmodel.core.robots import robot_profile
    from costmodel.model.fourier import heading_design

    run = synthetic_run(7, robot="pioneer3at", poses=60)
    student = make_student(None, [run], robot="pioneer3at", cost="velocity", channels=["elevation"], epochs=1,
                           seed=0, options={"window": 8, "architecture_id": "terrex-fourier-v1"})
    # the footprint window widened by the design's reach, as the direct training widens it
    assert student.window == heading_design(robot_profile("pioneer3at"))[0] > 8


def test_a_task_with_no_usable_sample_is_stored_as_skipped_and_so_are_its_students(tmp_path):
    for name, run in (("border", at_the_border(synthetic_run(3, poses=60))), ("test", synthetic_run(4, poses=60))):
        write_run(tmp_path / "pools" / f"{name}.h5", run)
    common = {"model": dataclasses.asdict(SPEC), "runs": ["pools/border.h5"], "test": ["pools/test.h5"],
              "epochs": 1, "seed": 0, "recipe": {"val_fraction": 0.0}}
    teacher = make_spec(variant="direct", mode="split", teacher=None, **common)
    teacher_key = task_key(teacher)
    result = execute(teacher, teacher_key, str(tmp_path))
    assert result[SKIPPED].startswith("no usable training samples") and result["test"] is None
    assert cached_result(tmp_path, teacher_key) == result              # stored: a rerun does not retry it
    assert not (tmp_path / "models" / teacher_key / "model.safetensors").exists()
    student = make_spec(variant="t0", mode="split", teacher=teacher_key, **common)
    follows = execute(student, task_key(student), str(tmp_path))
    assert follows[SKIPPED].startswith("its teacher trained nothing (no usable training samples")


def test_a_choice_with_no_validation_pose_is_a_skipped_case_not_a_crash(tmp_path, monkeypatch):
    from costmodel.experiments import outcomes as module
    from tests.testkit.dense import random_model

    from costmodel.learn.transfer.selection import NoValidationPoses, choose

    # the choice itself: held-out runs whose every window leaves the map give nothing to choose on
    border = at_the_border(synthetic_run(8, poses=60))
    student = make_student(None, [border], robot="scarab2", cost="velocity", channels=["elevation"], epochs=1,
                           seed=0, options={"window": 8})
    model = random_model(["elevation"], 8)
    candidates = {name: model for name in ("direct", "t0", "t4", "t8")}
    with pytest.raises(NoValidationPoses, match="no validation pose"):
        choose(candidates, student, [([border], [border], "fold 0")], lambda best: [])
    # the protocol counts such a case as skipped (the auto column's) and goes on
    row = get_protocol("pioneer", preset="quick").rows[0]
    case = Case(0, row, {"direct": "d"}, [], [], "teacher", {})

    def no_poses(*_):
        raise NoValidationPoses("no validation pose of the student's runs can be scored")

    monkeypatch.setattr(module, "auto_selection", no_poses)
    monkeypatch.setattr(module, "case_baselines", lambda cases, recipe: [{"rmse": 1.0, "mape": 1.0}] * len(cases))
    found, skips = module.outcomes([case], {"d": {"test": {"rmse": 1.0, "mape": 0.1}}}, tmp_path, {})
    assert found == [] and skips == [Skip(case, "auto", "no validation pose of the student's runs can be scored")]


def outcome(scenario: int, row: Row, direct: float, skipped_folds: dict[int, str] | None = None) -> Outcome:
    case = Case(scenario, row, {}, [], [], "teacher", {})
    selection = Selection(choice="direct", best_transfer="t0", prob_better=0.5, confidence=0.95, scores={},
                          split="", validation_groups=1, validation_blocks=1, skipped_folds=skipped_folds or {})
    rmse = {"direct": direct, "t0": direct, "t4": direct, "t8": direct, "auto": direct, "mean": 2.0}
    return Outcome(case, rmse, dict(rmse), selection)


def test_skipped_cases_are_counted_in_the_table_and_left_out_of_the_comparison(tmp_path):
    protocol = get_protocol("pioneer", preset="quick")
    first, second = protocol.rows[0], protocol.rows[1]
    case = Case(1, second, {"direct": "d", "t0": "a"}, [], [], "teacher", {})
    results = {"d": {"test": {"rmse": 1.0}}, "a": {SKIPPED: "no usable training samples in 1 student run(s)"}}
    skip = skip_of(case, results)
    assert skip == Skip(case, "t0", "no usable training samples in 1 student run(s)")
    assert skip_of(case, {**results, "a": {"test": {"rmse": 1.0}}}) is None
    found = [outcome(0, first, 1.0), outcome(0, second, 2.0, {2: "no usable training samples in 1 student run(s)"}),
             outcome(1, first, 1.0)]
    line = summary(protocol, found, skips=[skip])
    assert line["cases"] == 3 and line["skipped"] == 1 and line["skipped_folds"] == 1
    write_table_md(tmp_path / "TABLE.md", protocol, found, preset="quick", figures=[], run_info={}, skips=[skip])
    table = (tmp_path / "TABLE.md").read_text()
    section = table[table.index("## Skipped"):table.index("## Every case")]
    assert "1 case(s) skipped" in section and "1 further auto fold(s) left out" in section
    assert f"| 1 | {second.label} | {second.group} | case (t0) | no usable training samples" in section
    assert f"| 0 | {second.label} | {second.group} | auto fold 2 |" in section
    # beside another run: only the cases both have (the other run trained scenario 1's second row)
    other = [{"scenario": o.case.scenario, "row": o.case.row.label, "group": o.case.row.group, "rmse": o.rmse}
             for o in found] + [{"scenario": 1, "row": second.label, "group": second.group,
                                 "rmse": {name: 9.0 for name in ("direct", "t0", "t4", "t8", "auto")}}]
    lines = beside_lines(found, json.loads(json.dumps(other)), "other/results.json")
    assert "(1 case(s) only one of them has left out)" in lines[2]
    overall = next(line for line in lines if line.startswith("| **Overall**"))
    assert "(1.000)" in overall and "9.0" not in overall
    assert Path(tmp_path / "TABLE.md").is_file()
