"""How good a network's costs are: MAPE (thesis Eq. 11, the training loss) and RMSE (Eq. 4, how
models are judged), on window samples."""

from __future__ import annotations

import numpy as np
import torch
from scipy import stats

from costmodel.model.network import CostNet
from costmodel.model.samples import SampleSet

PREDICT_BATCH = 4096      # windows per forward call when a network predicts samples


def mape(predicted: np.ndarray, measured: np.ndarray) -> float:
    """Mean absolute percentage error, ``100 · mean(|y_t − y_p| / y_t)`` (Eq. 11)."""
    return float(100.0 * np.mean(np.abs(measured - predicted) / measured))


def rmse(predicted: np.ndarray, measured: np.ndarray) -> float:
    """Root mean square error (Eq. 4), in cost units."""
    return float(np.sqrt(np.mean((predicted.astype(np.float64) - measured) ** 2)))


def auc(score: np.ndarray, label: np.ndarray) -> float | None:
    """Area under the ROC curve of ``score`` for ``label`` (1 positive, 0 negative; NaN labels
    left out): the probability that a random positive scores above a random negative, ties
    counting one half (Mann-Whitney U). None without both classes."""
    keep = np.isfinite(label)
    score, label = np.asarray(score, np.float64)[keep], label[keep]
    positives = int(label.sum())
    negatives = label.size - positives
    if positives == 0 or negatives == 0:
        return None
    ranks = stats.rankdata(score)
    return float((ranks[label == 1].sum() - positives * (positives + 1) / 2) / (positives * negatives))


ECE_BINS = 10


def ece(probability: np.ndarray, label: np.ndarray, bins: int = ECE_BINS) -> float:
    """Expected calibration error: over ``bins`` equal-width bins of the predicted probability,
    the poses' share of the bin times |mean label − mean probability| in it."""
    probability, label = np.asarray(probability, np.float64), np.asarray(label, np.float64)
    which = np.clip((probability * bins).astype(int), 0, bins - 1)
    count = np.bincount(which, minlength=bins)
    gap = np.abs(np.bincount(which, weights=label, minlength=bins) - np.bincount(which, weights=probability,
                                                                                 minlength=bins))
    return float(gap.sum() / max(int(count.sum()), 1))


def classification_scores(probability: np.ndarray, label: np.ndarray) -> dict:
    """``{"auc", "brier", "ece", "rmse" (Brier's root), "positive_rate", "n"}`` of probabilities
    of the positive class (1) against 0/1 labels (NaN labels left out)."""
    keep = np.isfinite(label) & np.isfinite(probability)
    p, y = np.asarray(probability, np.float64)[keep], np.asarray(label, np.float64)[keep]
    brier = float(np.mean((p - y) ** 2)) if y.size else None
    return {"auc": auc(p, y), "brier": brier, "ece": ece(p, y) if y.size else None,
            "rmse": None if brier is None else float(np.sqrt(brier)),
            "positive_rate": float(y.mean()) if y.size else None, "n": int(y.size)}


def network_predictions(network: CostNet, features: torch.Tensor, batch_size: int = PREDICT_BATCH) -> np.ndarray:
    """The network's costs of window features (an NCHW tensor, :func:`as_tensor`), in eval mode."""
    network.eval()
    with torch.inference_mode():
        return torch.cat([network(features[i:i + batch_size]) for i in range(0, features.shape[0], batch_size)]).numpy()


def as_tensor(samples: SampleSet) -> torch.Tensor:
    """Window features as an NCHW tensor with channels-last strides (what oneDNN is fastest on)."""
    return torch.from_numpy(np.ascontiguousarray(samples.features.transpose(0, 2, 3, 1))).permute(0, 3, 1, 2)


def scores(network: CostNet, samples: SampleSet, classifier: bool = False) -> dict:
    """RMSE and MAPE of the network on the samples, and their number ``n``; a ``classifier``'s
    (0/1 labels): :func:`classification_scores`."""
    predicted = network_predictions(network, as_tensor(samples))
    if classifier:
        return classification_scores(predicted, samples.costs)
    return {"rmse": rmse(predicted, samples.costs), "mape": mape(predicted, samples.costs), "n": len(samples)}
