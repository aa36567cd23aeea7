"""How good a network's costs are: MAPE (thesis Eq. 11, the training loss) and RMSE (Eq. 4, how
models are judged), on window samples."""

from __future__ import annotations

import numpy as np
import torch

from costmodel.model.network import CostNet
from costmodel.model.samples import SampleSet

PREDICT_BATCH = 4096      # windows per forward call when a network predicts samples


def mape(predicted: np.ndarray, measured: np.ndarray) -> float:
    """Mean absolute percentage error, ``100 · mean(|y_t − y_p| / y_t)`` (Eq. 11)."""
    return float(100.0 * np.mean(np.abs(measured - predicted) / measured))


def rmse(predicted: np.ndarray, measured: np.ndarray) -> float:
    """Root mean square error (Eq. 4), in cost units."""
    return float(np.sqrt(np.mean((predicted.astype(np.float64) - measured) ** 2)))


def network_predictions(network: CostNet, features: torch.Tensor, batch_size: int = PREDICT_BATCH) -> np.ndarray:
    """The network's costs of window features (an NCHW tensor, :func:`as_tensor`), in eval mode."""
    network.eval()
    with torch.inference_mode():
        return torch.cat([network(features[i:i + batch_size]) for i in range(0, features.shape[0], batch_size)]).numpy()


def as_tensor(samples: SampleSet) -> torch.Tensor:
    """Window features as an NCHW tensor with channels-last strides (what oneDNN is fastest on)."""
    return torch.from_numpy(np.ascontiguousarray(samples.features.transpose(0, 2, 3, 1))).permute(0, 3, 1, 2)


def scores(network: CostNet, samples: SampleSet) -> dict:
    """RMSE and MAPE of the network on the samples, and their number ``n``."""
    predicted = network_predictions(network, as_tensor(samples))
    return {"rmse": rmse(predicted, samples.costs), "mape": mape(predicted, samples.costs), "n": len(samples)}
