"""From a protocol and its scenarios to the trainings to run (tasks) and the table's cases.

For each scenario and row: the teacher (a direct model on the teacher's runs), the student's
direct model and transfers T0, T4, T8 on the student's runs (the table's columns; each trained
on the fit runs of the student's split and validated on its held-out runs), and the same four on
the other cross-fitting folds of the student's runs (``frozen="auto"`` chooses on all folds and
returns fold 0's, the table's column). Identical trainings — the direct model two rows share, a
teacher several rows share — are one task (same key).
"""

from __future__ import annotations

from dataclasses import asdict, dataclass
from pathlib import Path

from costmodel.experiments.protocols import ROBOT_DEFAULT, ModelSpec, Protocol, Row
from costmodel.experiments.scenarios import Scenario, terrain_of_file
from costmodel.experiments.tasks import Task, make_spec, task_key
from costmodel.learn.transfer import DEFAULT_FOLDS, DIRECT, FROZEN_CHOICES, variant_name
from costmodel.learn.recipe import DEFAULT_ARCHITECTURES
from costmodel.learn.transfer.folds import fold_count
from costmodel.learn.transfer.variants import network_kind
from costmodel.model.network import ARCHITECTURE_ID

TRANSFERS = tuple(variant_name(l) for l in FROZEN_CHOICES)


@dataclass
class Case:
    """One row of one scenario: the keys of its trainings by column (``direct``, ``t0``,
    ``t4``, ``t8``: fold 0) and of the other folds' (``fold<k>:<variant>``, k ≥ 1; a fold the
    student's runs cannot make is a task that trains nothing); only ``direct`` for a
    direct-only row."""

    scenario: int
    row: Row
    tasks: dict[str, str]
    student_runs: list[Path]
    test_runs: list[Path]
    teacher: str | None
    recipe: dict   # the student's models' (their architecture among it when the protocol names one)


def row_architectures(architecture: str | None, row: Row) -> tuple[str | None, str | None]:
    """``(teacher's, student's)`` architecture ids of ``row`` under a protocol's ``architecture``
    (None: the thesis network for both, as None). ``"default"``: each robot's default for its
    cost (``DEFAULT_ARCHITECTURES``), else the one named. A transfer keeps the teacher's kind of
    network (``costmodel.learn.transfer.variants.network_kind``), so where the student's would be
    another kind the row's student models — direct, transfers, folds — are the teacher's
    architecture, and every candidate of a row scores the same poses."""
    if architecture is None:
        return None, None

    def chosen(spec: ModelSpec) -> str:
        if architecture == ROBOT_DEFAULT:
            return DEFAULT_ARCHITECTURES.get((spec.robot, spec.cost), ARCHITECTURE_ID)
        return architecture

    student = chosen(row.student)
    if row.teacher is None:
        return None, student
    teacher = chosen(row.teacher)
    return teacher, student if network_kind(student) == network_kind(teacher) else teacher


def _with_architecture(recipe: dict, architecture: str | None) -> dict:
    return recipe if architecture is None else {**recipe, "architecture_id": architecture}


def _weight(spec: dict) -> float:
    return len(spec["runs"]) * spec["epochs"] * (spec["model"]["window"] / 8) ** 2


def plan_trainings(protocol: Protocol, scenarios: list[Scenario], cache: Path) -> tuple[dict[str, Task], list[Case]]:
    """Tasks by key and the cases of ``protocol`` on ``scenarios``."""
    tasks: dict[str, Task] = {}

    def add(spec: dict, deps: tuple[str, ...]) -> str:
        key = task_key(spec)
        tasks.setdefault(key, Task(key, spec, deps, _weight(spec)))
        return key

    def rel(paths: list[Path]) -> list[str]:
        return [str(Path(path).relative_to(cache)) for path in paths]

    cases = []
    for scenario in scenarios:
        test = scenario.runs[protocol.test_role]
        for row in protocol.rows:
            teacher_architecture, student_architecture = row_architectures(protocol.architecture, row)
            recipe = _with_architecture(dict(protocol.recipe), student_architecture)
            student_runs = (scenario.runs["student"] + scenario.runs.get("student_extra", []))[:row.student_count]
            common = {"model": asdict(row.student), "runs": rel(student_runs), "epochs": row.epochs,
                      "seed": scenario.index, "recipe": recipe}
            keys = {DIRECT: add(make_spec(variant=DIRECT, mode="split", test=rel(test), teacher=None, **common), ())}
            teacher = None
            if row.teacher is not None:
                teacher = add(make_spec(variant=DIRECT, mode="split", model=asdict(row.teacher),
                                        runs=rel(scenario.runs[row.teacher_role]), test=[], epochs=row.epochs,
                                        seed=scenario.index, teacher=None,
                                        recipe=_with_architecture(dict(protocol.recipe), teacher_architecture)), ())
                for name in TRANSFERS:
                    keys[name] = add(make_spec(variant=name, mode="split", test=rel(test), teacher=teacher, **common),
                                     (teacher,))
                # a pool run's terrain is in its file name (the folds of costmodel.learn.transfer.folds)
                terrains = [terrain_of_file(path) for path in student_runs]
                for fold in range(1, fold_count(terrains, recipe["val_fraction"], DEFAULT_FOLDS)):
                    for name in (DIRECT, *TRANSFERS):
                        keys[f"fold{fold}:{name}"] = add(
                            {**make_spec(variant=name, mode="fold", test=[], teacher=None if name == DIRECT else teacher,
                                         **common), "fold": fold},
                            () if name == DIRECT else (teacher,))
            cases.append(Case(scenario.index, row, keys, list(student_runs), list(test), teacher, recipe))
    return tasks, cases
