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

from dataclasses import dataclass, replace
from typing import cast
from pathlib import Path

from costmodel.experiments.baseline import case_baselines
from costmodel.experiments.training_plan import TRANSFERS, Case
from costmodel.experiments.pools import load_runs
from costmodel.experiments.protocols import BASELINE
from costmodel.experiments.tasks import SKIPPED, model_dir
from costmodel.learn.transfer import DEFAULT_FOLDS, DIRECT, Selection, choose, fold_splits, make_student
from costmodel.learn.transfer.selection import NoValidationPoses


@dataclass
class Outcome:
    """A case's test scores by column (``direct``, ``t0``, ``t4``, ``t8``, ``auto``, and the
    constant baseline ``mean``) and the auto selection (None for a direct-only row)."""

    case: Case
    rmse: dict[str, float]
    mape: dict[str, float]
    selection: Selection | None


@dataclass
class Skip:
    """A case with no outcome, and why: one of its table columns' trainings (fold 0's, or its
    teacher's) trained nothing (``costmodel.experiments.tasks.skip``), or — ``column`` ``"auto"`` —
    fold 0's held-out runs have no pose to choose on (``transfer(frozen="auto")``'s error)."""

    case: Case
    column: str
    reason: str

    def record(self) -> dict:
        return {"scenario": self.case.scenario, "row": self.case.row.label, "group": self.case.row.group,
                "column": self.column, "reason": self.reason}


def skip_of(case: Case, results: dict[str, dict]) -> Skip | None:
    """The :class:`Skip` of ``case`` when a training of one of its columns was skipped, else None."""
    for name in (DIRECT, *TRANSFERS):
        if name in case.tasks and SKIPPED in results[case.tasks[name]]:
            return Skip(case, name, results[case.tasks[name]][SKIPPED])
    return None


def auto_selection(case: Case, cache: Path, epochs: int, results: dict[str, dict]) -> Selection:
    """What ``frozen="auto"`` chooses for ``case``, from its cached selection trainings (of any
    architecture: ``costmodel.load_model``); a further fold whose trainings were skipped (no
    usable sample in its fit runs) is left out, as ``costmodel.learn.transfer.api.usable_folds``
    leaves it out of ``transfer``."""
    from costmodel.learn.training import TrainedModel
    from costmodel.model.loading import load_model

    def regressor(key: str) -> TrainedModel:   # the protocols' trainings: cost regressors, never a stacked classifier
        return cast(TrainedModel, load_model(model_dir(cache, key)))

    recipe = case.recipe
    teacher = load_model(model_dir(cache, case.teacher))
    runs = load_runs(case.student_runs)
    spec = case.row.student
    student = make_student(teacher, runs, robot=spec.robot, cost=spec.cost, channels=list(spec.channels),
                           epochs=epochs, seed=case.scenario, options={**recipe, "window": spec.window})
    splits = fold_splits(runs, student.opts["val_fraction"], case.scenario, DEFAULT_FOLDS)
    skipped = {k: results[case.tasks[f"fold{k}:{DIRECT}"]][SKIPPED] for k in range(1, len(splits))
               if SKIPPED in results[case.tasks[f"fold{k}:{DIRECT}"]]}
    kept = [k for k in range(len(splits)) if k not in skipped]
    first = {name: regressor(case.tasks[name]) for name in (DIRECT, *TRANSFERS)}
    selection = choose(first, student, [splits[k] for k in kept],
                       lambda best: [{name: regressor(case.tasks[f"fold{k}:{name}"])
                                      for name in (DIRECT, best)} for k in kept[1:]])
    return replace(selection, skipped_folds=skipped)


def outcomes(cases: list[Case], results: dict[str, dict], cache: Path, recipe: dict) -> tuple[list[Outcome],
                                                                                                list[Skip]]:
    """The :class:`Outcome` of every case that trained, and the :class:`Skip` of every other."""
    found, skips = [], []
    for case, baseline in zip(cases, case_baselines(cases, recipe)):
        if (skipped := skip_of(case, results)) is not None:
            skips.append(skipped)
            continue
        columns = [name for name in (DIRECT, *TRANSFERS) if name in case.tasks]
        rmse = {name: results[case.tasks[name]]["test"]["rmse"] for name in columns}
        mape = {name: results[case.tasks[name]]["test"]["mape"] for name in columns}
        selection = None
        if case.teacher is not None:
            try:
                selection = auto_selection(case, cache, case.row.epochs, results)
            except NoValidationPoses as exc:   # what transfer(frozen="auto") stops with: counted, not fatal
                skips.append(Skip(case, "auto", str(exc)))
                continue
            rmse["auto"], mape["auto"] = rmse[selection.choice], mape[selection.choice]
        rmse[BASELINE], mape[BASELINE] = baseline["rmse"], baseline["mape"]
        found.append(Outcome(case, rmse, mape, selection))
    return found, skips
