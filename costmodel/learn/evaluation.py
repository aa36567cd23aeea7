"""Judging a trained model on runs: RMSE (thesis Eq. 4) and MAPE (Eq. 11) over the poses whose
windows it can score (the per-pose predictions: ``costmodel.model.predictions``)."""

from __future__ import annotations

from costmodel.core.errors import TerrexError
from costmodel.core.run import Run
from costmodel.core.traversability import TRAVERSABLE
from costmodel.learn.metrics import scores
from costmodel.model.cost_model import CostModel
from costmodel.model.samples import extract_samples


def evaluate(model: CostModel, runs: list[Run]) -> dict:
    """RMSE (Eq. 4) and MAPE (Eq. 11) of ``model`` on the poses of ``runs`` whose windows it
    can score (the same rule as training); ``{"rmse": .., "mape": .., "n": poses scored}``; a
    traversability model's against the runs' ``traversable`` label:
    ``costmodel.learn.metrics.classification_scores`` (AUC, Brier, ECE, n)."""
    if not runs:
        raise TerrexError("evaluation needs at least one run")
    for run in runs:
        model.check_map(run.map)
    samples = extract_samples(runs, channels=model.channels, window=model.window, cost=model.cost_method,
                              max_unknown_fraction=model.max_unknown_fraction, scales=model.scales,
                              frame=model.window_frame, ahead=model.window_ahead)
    if len(samples) == 0:
        raise TerrexError(f"no pose of the {len(runs)} run(s) can be scored (dropped: {samples.dropped})")
    return scores(model.network, samples, classifier=model.cost_method == TRAVERSABLE)
