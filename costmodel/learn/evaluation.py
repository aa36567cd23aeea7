"""Judging a trained model on runs: RMSE (thesis Eq. 4) and MAPE (Eq. 11) over the poses whose
windows it can score (the per-pose predictions: ``costmodel.model.predictions``)."""

from __future__ import annotations

from collections.abc import Sequence
from typing import NoReturn

import numpy as np

from costmodel.core.errors import TerrexError
from costmodel.core.run import Run
from costmodel.core.traversability import TRAVERSABLE
from costmodel.learn.metrics import classification_scores, mape, rmse, scores
from costmodel.model.cost_model import CostModel
from costmodel.model.predictions import pose_predictions
from costmodel.model.residual import ResidualModel
from costmodel.model.samples import SampleSet, extract_samples
from costmodel.model.stacked import StackedClassifier


def evaluate(model: CostModel | ResidualModel | StackedClassifier, runs: list[Run]) -> dict:
    """RMSE (Eq. 4) and MAPE (Eq. 11) of ``model`` on the poses of ``runs`` whose windows it
    can score (the same rule as training); ``{"rmse": .., "mape": .., "n": poses scored}``; a
    traversability model's against the runs' ``traversable`` label:
    ``costmodel.learn.metrics.classification_scores`` (AUC, Brier, ECE, n)."""
    if not runs:
        raise TerrexError("evaluation needs at least one run")
    for run in runs:
        model.check_map(run.map)
    if isinstance(model, ResidualModel):   # its linear part is not in the network: scored per pose
        predicted, measured, _ = pose_scores(model, runs)
        if measured.size == 0:
            _no_poses(model, runs)
        return {"rmse": rmse(predicted, measured), "mape": mape(predicted, measured), "n": int(measured.size)}
    if isinstance(model, StackedClassifier):   # its stack's features are not in the network: scored per pose
        found = classification_scores(np.concatenate([pose_predictions(model, run) for run in runs]),
                                      np.concatenate([run.cost(TRAVERSABLE) for run in runs]))
        if found["n"] == 0:
            _no_poses(model, runs)
        return found
    samples = _samples(model, runs)
    if len(samples) == 0:
        _no_poses(model, runs, samples)
    return scores(model.network, samples, classifier=model.cost_method == TRAVERSABLE)


def _samples(model: CostModel | ResidualModel | StackedClassifier, runs: list[Run]) -> SampleSet:
    """The training rule's samples of ``runs`` for ``model``'s windows."""
    return extract_samples(runs, channels=model.channels, window=model.window, cost=model.cost_method,
                           max_unknown_fraction=model.max_unknown_fraction, scales=model.scales,
                           frame=model.window_frame, ahead=model.window_ahead)


def _no_poses(model: CostModel | ResidualModel | StackedClassifier, runs: list[Run], samples: SampleSet | None = None) -> NoReturn:
    """The error of an evaluation that scores no pose (why: the samples' dropped counts)."""
    dropped = (samples if samples is not None else _samples(model, runs)).dropped
    raise TerrexError(f"no pose of the {len(runs)} run(s) can be scored (dropped: {dropped})")


def pose_scores(model: ResidualModel, runs: Sequence[Run]) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """``(predicted, measured, run index)`` of every pose of ``runs`` that ``model`` scores
    (``ResidualModel.score_cells`` at the pose's cell and yaw: the window rule of training) and
    whose cost is a positive finite number — the poses, in order, of the samples
    ``extract_samples`` makes of them without ``average_cells``."""
    parts = []
    for index, run in enumerate(runs):
        predicted = pose_predictions(model, run)
        measured = run.cost(model.cost_method)
        keep = np.isfinite(predicted) & np.isfinite(measured) & (measured > 0)
        parts.append((predicted[keep], measured[keep].astype(np.float32), np.full(int(keep.sum()), index)))
    predicted, measured, of_run = (np.concatenate([part[k] for part in parts]) for k in range(3))
    return predicted, measured, of_run
