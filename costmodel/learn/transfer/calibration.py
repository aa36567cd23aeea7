"""The student's output scale: the teacher's output bias moved, in one step, to the optimum
of the training loss on the student's samples."""

from __future__ import annotations

from collections.abc import Callable

import numpy as np
import torch

from costmodel.model.network import TrunkNet
from costmodel.model.samples import SampleSet
from costmodel.learn.metrics import sample_predictions


def loss_optimal_shift(raw_log_costs: np.ndarray, measured: np.ndarray, adjust: Callable[[np.ndarray], np.ndarray],
                       *, loss: str = "mape", span: float = 8.0, step: float = 0.005) -> float:
    """The shift ``δ`` of the unadjusted log-costs ``z`` minimising the training ``loss``
    (``"mape"``, Eq. 11, or ``"mse"``) of ``adjust(z + δ)`` against ``measured``, searched on
    a grid of ``step`` over ``±span`` (the output is monotone in ``δ``; a grid finds the
    global minimum of this one-parameter, piecewise-smooth loss without assumptions about its
    shape)."""
    shifts = np.arange(-span, span + step / 2, step)
    z = raw_log_costs.astype(np.float64)
    y = measured.astype(np.float64)
    value = np.empty(shifts.size)
    for start in range(0, shifts.size, 64):
        error = y - adjust(z[None, :] + shifts[start:start + 64, None])
        value[start:start + 64] = (np.mean(np.abs(error) / y, axis=1) if loss == "mape"
                                   else np.mean(np.square(error), axis=1))
    return float(shifts[int(np.argmin(value))])


def calibrate_output(network: TrunkNet, samples: SampleSet, loss: str = "mape") -> float:
    """Shift the output layer's bias of the log-cost (layer 13, never frozen: a
    ``terrex-cnn-v1`` network's one output, a heading-aware one's ``a0``, so every heading
    moves alike) to the value that minimises the
    training ``loss`` of the teacher's predictions on the student's ``samples``
    (:func:`loss_optimal_shift`). A teacher's costs may live on another scale (Spot's angle
    cost is about 1.1, Scarab II's slope cost about 6); moving the bias there by gradient
    steps of about ``lr`` each would spend thousands of steps and distort the rest of the
    network meanwhile. Direct training starts its bias at the student's mean cost: both start
    at the student's scale. Returns the shift."""
    z = sample_predictions(network, samples, raw=True)    # at each sample's yaw for a heading-aware one
    architecture = network.architecture

    def adjust(values: np.ndarray) -> np.ndarray:
        return architecture.adjust(torch.from_numpy(values)).numpy()

    shift = loss_optimal_shift(z, samples.costs, adjust, loss=loss)
    with torch.no_grad():
        network.body.dense2.bias[0] += shift
    return shift
