"""How good a network's costs are: MAPE (thesis Eq. 11, the training loss) and RMSE (Eq. 4, how
models are judged), on window samples; and how a network is asked for them — a heading-aware
``FourierNet`` (``costmodel.model.fourier``) takes each window's heading beside it, as the
:func:`heading_inputs` of the samples' yaw.

**Each distinct window once.** A robot's poses crowd its cells (on scarab2's simulated runs
5400 poses fall in 954 distinct windows, 18 %), and a network in inference mode gives a window
the same output whichever pose it came from: :func:`network_predictions` runs the network on
the distinct windows (:func:`unique_windows`) and gives each sample its window's output — a
heading-aware network's coefficients, evaluated at the sample's own heading. (Training shares
work another way, the trunk over map crops of overlapping windows: ``costmodel.learn.crops``.)"""

from __future__ import annotations

import numpy as np
import torch
from scipy import stats

from costmodel.core.errors import TerrexError
from costmodel.model.ensemble import EnsembleNet
from costmodel.model.fourier import FourierNet, heading_basis
from costmodel.model.network import TrunkNet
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


def heading_inputs(network: TrunkNet, yaw: np.ndarray | torch.Tensor | None) -> torch.Tensor | None:
    """What ``network`` takes beside its windows: for a ``FourierNet`` (or an ensemble of them) the
    :func:`~costmodel.model.fourier.heading_basis` rows of the windows' headings ``yaw``
    (radians) ``[N, 2M + 1]``, float32; None for a network that does not see the heading."""
    members = list(network.members) if isinstance(network, EnsembleNet) else [network]
    if not isinstance(members[0], FourierNet):
        return None
    if yaw is None:
        raise TerrexError("a heading-aware network needs each sample's yaw")
    values = yaw.numpy() if isinstance(yaw, torch.Tensor) else np.asarray(yaw)
    return torch.from_numpy(heading_basis(values, members[0].architecture.harmonics).astype(np.float32))


def network_costs(network: TrunkNet, features: torch.Tensor, basis: torch.Tensor | None,
                  raw: bool = False) -> torch.Tensor:
    """The network's costs ``[N]`` (with ``raw``: unadjusted log-costs) of window features at
    the headings ``basis`` (:func:`heading_inputs`; None for a network without them)."""
    if basis is None:
        return network.raw_log_cost(features) if raw else network(features)
    return network.raw_log_cost(features, basis) if raw else network(features, basis)


def unique_windows(features: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
    """``(distinct windows, index)``: the distinct windows of ``features`` ``[N, C, h, w]``
    (bit for bit; channels-last strides, :func:`as_tensor`) and, per window of ``features``,
    the row of its copy among them (int64 ``[N]``)."""
    if features.shape[0] == 0:
        return features, torch.zeros(0, dtype=torch.int64)
    rows = np.ascontiguousarray(features.detach().permute(0, 2, 3, 1).numpy()).reshape(features.shape[0], -1)
    keys = rows.view(np.dtype((np.void, rows.shape[1] * rows.itemsize))).ravel()
    _, first, inverse = np.unique(keys, return_index=True, return_inverse=True)
    return features[torch.from_numpy(first)], torch.from_numpy(inverse.reshape(-1).astype(np.int64))


def network_predictions(network: TrunkNet, features: torch.Tensor, basis: torch.Tensor | None = None,
                        batch_size: int = PREDICT_BATCH, raw: bool = False,
                        windows: tuple[torch.Tensor, torch.Tensor] | None = None) -> np.ndarray:
    """The network's costs of window features (an NCHW tensor, :func:`as_tensor`) at the
    headings ``basis`` (:func:`heading_inputs`), in eval mode; ``raw``: unadjusted log-costs.
    Each distinct window runs through the network once (module docstring); ``windows``: the
    :func:`unique_windows` of ``features`` when the caller keeps them (a validation set scored
    every epoch). Equal to running every window (:func:`network_costs`) to float tolerance."""
    network.eval()
    if basis is not None and not isinstance(network, FourierNet):
        # an ensemble of heading-aware networks: its mean cost is no one series; every window runs
        with torch.inference_mode():
            return torch.cat([network_costs(network, features[i:i + batch_size], basis[i:i + batch_size], raw)
                              for i in range(0, features.shape[0], batch_size)]).numpy()
    distinct, index = unique_windows(features) if windows is None else windows
    if index.shape[0] == 0:
        return np.zeros(0, dtype=np.float32)
    with torch.inference_mode():
        if not isinstance(network, FourierNet):
            return _rows([network_costs(network, distinct[i:i + batch_size], None, raw)
                          for i in range(0, distinct.shape[0], batch_size)], index).numpy()
        if basis is None:
            raise TerrexError("a heading-aware network needs each sample's yaw")
        per_window = [network.coefficients(distinct[i:i + batch_size]) for i in range(0, distinct.shape[0], batch_size)]
        z = (_rows(per_window, index) * basis.to(distinct.dtype)).sum(dim=1)
        return (z if raw else network.architecture.adjust(z)).numpy()


def _rows(parts: list[torch.Tensor], index: torch.Tensor) -> torch.Tensor:
    """The distinct windows' outputs (``parts``, in batches) at each sample's ``index``."""
    return torch.cat(parts)[index]


def as_tensor(samples: SampleSet) -> torch.Tensor:
    """Window features as an NCHW tensor with channels-last strides (what oneDNN is fastest on)."""
    return torch.from_numpy(np.ascontiguousarray(samples.features.transpose(0, 2, 3, 1))).permute(0, 3, 1, 2)


def sample_predictions(network: TrunkNet, samples: SampleSet, raw: bool = False) -> np.ndarray:
    """The network's costs of the samples (at their yaw for a heading-aware network)."""
    return network_predictions(network, as_tensor(samples), heading_inputs(network, samples.yaw), raw=raw)


def scores(network: TrunkNet, samples: SampleSet, classifier: bool = False) -> dict:
    """RMSE and MAPE of the network on the samples, and their number ``n``; a ``classifier``'s
    (0/1 labels): :func:`classification_scores`."""
    predicted = sample_predictions(network, samples)
    if classifier:
        return classification_scores(predicted, samples.costs)
    return {"rmse": rmse(predicted, samples.costs), "mape": mape(predicted, samples.costs), "n": len(samples)}
