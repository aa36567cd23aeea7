"""A model's cost at each pose of a run: what evaluation, ``terrex eval --predictions`` and the
experiments compare with the measured costs."""

from __future__ import annotations

import numpy as np

from costmodel.core.run import Run
from costmodel.model.cost_model import CostModel
from costmodel.model.ensemble import sigma
from costmodel.model.members import member_models
from costmodel.model.residual import ResidualModel
from costmodel.model.stacked import StackedClassifier


def pose_predictions(model: CostModel | ResidualModel | StackedClassifier, run: Run) -> np.ndarray:
    """The model's cost at each pose of ``run`` (its window alone, ``score_cells`` at the
    pose's cell and, for a robot-frame or heading-aware model, its yaw): float32 ``[N]``, NaN
    where the window cannot be scored."""
    rows, cols = run.pose_cells()
    return model.score_cells(run.map, rows, cols, yaw=run.trajectory.yaw)


def pose_predictions_sigma(model: CostModel, run: Run) -> tuple[np.ndarray, np.ndarray | None]:
    """``(mean, σ)`` of the model at each pose of ``run`` (:func:`pose_predictions` per
    member); σ None for a single model."""
    if model.members == 1:
        return pose_predictions(model, run), None
    costs = np.stack([pose_predictions(member, run) for member in member_models(model)])
    return costs.mean(axis=0).astype(np.float32), sigma(costs, model.card["ensemble"]["sigma_floor"])
