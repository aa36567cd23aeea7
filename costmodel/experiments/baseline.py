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

from costmodel.experiments.protocols import ModelSpec
from costmodel.run import Run
from costmodel.samples import DEFAULT_MAX_UNKNOWN_FRACTION, extract_samples
from costmodel.training import mape, rmse


def constant_baseline(student_runs: Sequence[Run], test_runs: Sequence[Run], spec: ModelSpec,
                      recipe: dict) -> dict:
    """``{"rmse", "mape", "level", "n"}`` of predicting ``level`` — the mean training target of
    ``spec``'s samples on ``student_runs`` — at every scorable pose of ``test_runs``."""
    def samples(runs: Sequence[Run], average_cells: bool):
        return extract_samples(runs, channels=spec.channels, window=spec.window, cost=spec.cost,
                               average_cells=average_cells,
                               max_unknown_fraction=recipe.get("max_unknown_fraction", DEFAULT_MAX_UNKNOWN_FRACTION))

    level = float(np.mean(samples(student_runs, bool(recipe.get("average_cells", False))).costs))
    measured = samples(test_runs, False).costs
    predicted = np.full(measured.shape, level, dtype=np.float64)
    return {"rmse": rmse(predicted, measured), "mape": mape(predicted, measured), "level": level,
            "n": int(measured.size)}
