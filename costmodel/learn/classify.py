"""The traversability classifier: ``costmodel.train(..., cost="traversable")`` trains a
network whose output, with ``c_max = 1``, is P(not traversable) of the window
(``p = tanh(exp(z))``), on the BCE loss against the label of ``costmodel.core.traversability``;
then calibrates it on the validation terrains. Either architecture: ``terrex-cnn-v1`` (z the
last linear layer's one output: one P per window, whatever the heading) or the heading-aware
``terrex-fourier-v1`` (``architecture_id``; z(θ) its Fourier series in the heading, each pose
fit at its own yaw: P per heading, a costmap's ``p_stuck`` per heading bin ``[K, H, W]``).

**Calibration** (in the network's own link): ``z → z / T + b`` ("platt": the temperature ``T``
and a shift ``b``; "temperature": ``T`` alone, ``b`` = 0) minimising the BCE of the validation
terrains' samples ("samples": as the recipe extracts them, one cell mean per visited cell and
heading bin with ``average_cells``; "poses": every validation pose with its 0/1 label, the unit
the held-out scores count), each at its own yaw for a heading-aware network, folded into the
last layer (``dense2``) so that the saved network's output is the calibrated probability and
every scoring path (costmaps of every format, per-pose predictions, ensembles) gives it as it
is. z is linear in dense2's outputs for both networks (the Fourier head's z(θ) is the heading
basis times the centre's own coefficients plus fixed readout stencils of the others), so
dividing dense2 by ``T`` divides z by ``T`` at every heading, and ``b`` goes to the bias of the
output whose basis function is the constant 1: the single output, or the Fourier head's own
``a0``. (An isotonic map would not fold into a linear layer, so it would be code at every
scoring path or data each path must apply: not offered.)
The card's ``training.calibration`` records the method, the samples, ``T``, ``b`` and the
validation BCE and ECE before and after; without validation poses of both classes the network
is kept as trained (T = 1).
"""

from __future__ import annotations

import numpy as np
import torch
from scipy import optimize

from costmodel.core.errors import TerrexError
from costmodel.learn.metrics import ece, sample_predictions
from costmodel.learn.recipe import CALIBRATION_SAMPLES, CALIBRATION_SCOPES, CALIBRATIONS
from costmodel.model.network import MAX_LOG_COST, MIN_LOG_COST, TrunkNet
from costmodel.model.samples import SampleSet

# what a classifier training sets over the recipe: probabilities in (0, 1), the BCE loss, and no
# fall-back toward the constant (calibration on the validation terrains takes its place)
CLASSIFIER_OPTIONS = {"loss": "bce", "fallback": None}
PROBABILITY_CEILING = 1.0
# A robot's classifier architecture when the training names none (others: terrex-cnn-v1): the
# inner cross-validation of the label's generalization rows chose the heading-aware network for
# the Pioneer in 5 of 6 outer folds, on each fold's training heightmaps only (docs/results.md
# "Round 3"); for Scarab II a robot-frame terrex-cnn-v1 window ahead in 3 of 4.
CLASSIFIER_ARCHITECTURES = {"pioneer3at": "terrex-fourier-v1"}


def classifier_architecture(robot: str) -> str | None:
    """The classifier architecture of ``robot`` (:data:`CLASSIFIER_ARCHITECTURES`; None: the
    caller's default, ``terrex-cnn-v1``)."""
    return CLASSIFIER_ARCHITECTURES.get(robot)


def probability(z: np.ndarray) -> np.ndarray:
    """The network's output of scores ``z`` at ``c_max`` 1 (``Architecture.adjust``)."""
    return np.tanh(np.exp(np.clip(z, MIN_LOG_COST, MAX_LOG_COST)))


def log_loss(p: np.ndarray, y: np.ndarray) -> float:
    p = np.clip(p, 1e-6, 1.0 - 1e-6)
    return float(-np.mean(y * np.log(p) + (1.0 - y) * np.log1p(-p)))


def scores_z(network: TrunkNet, samples: SampleSet) -> np.ndarray:
    """The network's unadjusted scores z of the samples' windows (at their yaw for a
    heading-aware network; eval mode)."""
    return sample_predictions(network, samples, raw=True).astype(np.float64)


def calibrate(network: TrunkNet, val_samples: SampleSet | None, method: str = "platt",
              samples: str = "samples", scope: str = "member") -> dict:
    """Fit ``T`` (and ``b`` for ``method`` "platt") on ``val_samples`` (module docstring;
    ``samples`` names what they are, for the record) and fold them into ``network``'s last
    layer in place; the card's ``calibration`` record. ``scope`` (checked here, where a training
    calibrates): "ensemble" asks an ensemble to replace this map by one over its members
    (``costmodel.learn.pooled_calibration``)."""
    if method not in CALIBRATIONS:
        raise TerrexError(f"unknown calibration {method!r} (known: {', '.join(CALIBRATIONS)})")
    if samples not in CALIBRATION_SAMPLES:
        raise TerrexError(f"unknown calibration samples {samples!r} (known: {', '.join(CALIBRATION_SAMPLES)})")
    if scope not in CALIBRATION_SCOPES:
        raise TerrexError(f"unknown calibration scope {scope!r} (known: {', '.join(CALIBRATION_SCOPES)})")
    if val_samples is None or len(val_samples) == 0 or np.unique(val_samples.costs).size < 2:
        return {"method": "none", "temperature": 1.0, "shift": 0.0,
                "reason": "no validation poses of both classes"}
    z, y = scores_z(network, val_samples), val_samples.costs.astype(np.float64)
    temperature, shift = fit_calibration(z, y, method)
    fold_calibration(network, temperature, shift)
    return {"method": method, "samples": samples, **calibration_record(z, y, temperature, shift)}


def calibration_record(z: np.ndarray, y: np.ndarray, temperature: float, shift: float) -> dict:
    """The card's record of the map ``z → z / temperature + shift`` fitted on scores ``z`` with
    labels ``y``: the map, the number of validation poses, their BCE and ECE before and after."""
    before, after = probability(z), probability(z / temperature + shift)
    return {"temperature": temperature, "shift": shift, "val_poses": int(y.size),
            "val_bce_before": log_loss(before, y), "val_bce_after": log_loss(after, y),
            "val_ece_before": ece(before, y), "val_ece_after": ece(after, y)}


def fit_calibration(z: np.ndarray, y: np.ndarray, method: str = "platt") -> tuple[float, float]:
    """``(T, b)`` of the map ``z → z / T + b`` (``b`` = 0 for "temperature") minimising the BCE
    of scores ``z`` against labels ``y`` (0/1, or cell means in [0, 1])."""
    shifted = method == "platt"

    def loss(params: np.ndarray) -> float:
        return log_loss(probability(z / np.exp(params[0]) + (params[1] if shifted else 0.0)), y)

    found = optimize.minimize(loss, np.zeros(2 if shifted else 1), method="Nelder-Mead",
                              options={"xatol": 1e-4, "fatol": 1e-7})
    return float(np.exp(found.x[0])), float(found.x[1]) if shifted else 0.0


def fold_calibration(network: TrunkNet, temperature: float, shift: float) -> None:
    """Make ``network``'s scores ``z → z / temperature + shift`` at every heading, in place, in
    its last layer (module docstring: z is linear in dense2's outputs)."""
    dense = network.body.dense2
    with torch.no_grad():
        dense.weight.div_(temperature)
        dense.bias.div_(temperature)
        dense.bias[0] += shift      # the output whose heading basis function is 1 (module docstring)
