"""The constant predictor a learned cost model has to beat: one number everywhere.

The number is the mean of the training targets the student's models see (the samples of
``extract_samples`` on the student's runs, with the recipe's ``average_cells`` and the
unknown-cell rule), and it is scored on exactly the poses the models are scored on
(the test runs' samples, one per pose, Eq. 4 and Eq. 11). A directly trained network starts
as this constant (its output bias is initialised to the mean training target), so a model
whose test RMSE is not below this column has learned nothing about the terrain that the
student's average cost does not already say.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from costmodel.experiments.training_plan import Case
from costmodel.experiments.pools import load_runs
from costmodel.experiments.protocols import ModelSpec
from costmodel.core.run import Run
from costmodel.model.samples import extract_samples
from costmodel.learn.metrics import mape, rmse
from costmodel.learn.recipe import TRAIN_OPTIONS


def constant_baseline(student_runs: Sequence[Run], test_runs: Sequence[Run], spec: ModelSpec,
                      recipe: dict) -> dict:
    """``{"rmse", "mape", "level", "n"}`` of predicting ``level`` — the mean training target of
    ``spec``'s samples on ``student_runs`` — at every scorable pose of ``test_runs``.
    ``recipe``: training options; the ones it leaves out take ``costmodel.train``'s defaults."""
    opts = {**TRAIN_OPTIONS, **recipe}

    def samples(runs: Sequence[Run], average_cells: bool):
        return extract_samples(runs, channels=spec.channels, window=spec.window, cost=spec.cost,
                               average_cells=average_cells, max_unknown_fraction=opts["max_unknown_fraction"])

    level = float(np.mean(samples(student_runs, opts["average_cells"]).costs))
    measured = samples(test_runs, False).costs
    predicted = np.full(measured.shape, level, dtype=np.float64)
    return {"rmse": rmse(predicted, measured), "mape": mape(predicted, measured), "level": level,
            "n": int(measured.size)}


def case_baselines(cases: Sequence[Case], recipe: dict) -> list[dict]:
    """:func:`constant_baseline` of every case, in order; the rows of a scenario that share
    the student's runs, test runs and model are scored once."""
    found: dict[tuple, dict] = {}
    for case in cases:
        key = (tuple(case.student_runs), tuple(case.test_runs), case.row.student)
        if key not in found:
            found[key] = constant_baseline(load_runs(case.student_runs), load_runs(case.test_runs),
                                           case.row.student, recipe)
    return [found[(tuple(c.student_runs), tuple(c.test_runs), c.row.student)] for c in cases]
