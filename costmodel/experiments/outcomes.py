"""Each case's test RMSE per column, what ``frozen="auto"`` chose for it, and the constant
baseline (``mean``, :mod:`costmodel.experiments.baseline`) beside them.

The auto column is not a separate training: ``costmodel.transfer(frozen="auto")`` trains the
four variants on fold 0 of the student's runs and, when fold 0's best transfer passes the
screen, direct and it on the further cross-fitting folds; it chooses with
:func:`costmodel.learn.transfer.choose` and returns fold 0's chosen one as trained — the
table's column of that variant. (The protocols train every variant on every fold, the
tables need fold 0's only and ``choose`` reads what it needs.) Here the same functions run on
the cached trainings, so the auto column is exactly what ``transfer`` returns.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

from costmodel.experiments.baseline import case_baselines
from costmodel.experiments.training_plan import TRANSFERS, Case
from costmodel.experiments.pools import load_runs
from costmodel.experiments.protocols import BASELINE
from costmodel.experiments.tasks import model_dir
from costmodel.learn.transfer import DEFAULT_FOLDS, DIRECT, Selection, choose, fold_splits, make_student


@dataclass
class Outcome:
    """A case's test scores by column (``direct``, ``t0``, ``t4``, ``t8``, ``auto``, and the
    constant baseline ``mean``) and the auto selection (None for a direct-only row)."""

    case: Case
    rmse: dict[str, float]
    mape: dict[str, float]
    selection: Selection | None


def auto_selection(case: Case, cache: Path, epochs: int) -> Selection:
    """What ``frozen="auto"`` chooses for ``case``, from its cached selection trainings (of any
    architecture: ``costmodel.load_model``)."""
    from costmodel.model.loading import load_model

    recipe = case.recipe
    teacher = load_model(model_dir(cache, case.teacher))
    runs = load_runs(case.student_runs)
    spec = case.row.student
    student = make_student(teacher, runs, robot=spec.robot, cost=spec.cost, channels=list(spec.channels),
                           epochs=epochs, seed=case.scenario, options={**recipe, "window": spec.window})
    splits = fold_splits(runs, student.opts["val_fraction"], case.scenario, DEFAULT_FOLDS)
    first = {name: load_model(model_dir(cache, case.tasks[name])) for name in (DIRECT, *TRANSFERS)}
    return choose(first, student, splits,
                  lambda best: [{name: load_model(model_dir(cache, case.tasks[f"fold{k}:{name}"]))
                                 for name in (DIRECT, best)} for k in range(1, len(splits))])


def outcomes(cases: list[Case], results: dict[str, dict], cache: Path, recipe: dict) -> list[Outcome]:
    """The :class:`Outcome` of every case."""
    found = []
    for case, baseline in zip(cases, case_baselines(cases, recipe)):
        columns = [name for name in (DIRECT, *TRANSFERS) if name in case.tasks]
        rmse = {name: results[case.tasks[name]]["test"]["rmse"] for name in columns}
        mape = {name: results[case.tasks[name]]["test"]["mape"] for name in columns}
        selection = None
        if case.teacher is not None:
            selection = auto_selection(case, cache, case.row.epochs)
            rmse["auto"], mape["auto"] = rmse[selection.choice], mape[selection.choice]
        rmse[BASELINE], mape[BASELINE] = baseline["rmse"], baseline["mape"]
        found.append(Outcome(case, rmse, mape, selection))
    return found
