"""The recipe's fall-back toward the constant: when the validation terrains say the network is
no better than predicting the training mean everywhere, the network becomes that constant or
is pulled toward it (folded into its output layer, so artifacts and costmaps do it exactly)."""

from __future__ import annotations

import numpy as np
import torch

from costmodel.core.errors import TerrexError
from costmodel.learn.metrics import rmse, sample_predictions, scores
from costmodel.learn.recipe import FALLBACKS
from costmodel.model.network import TrunkNet
from costmodel.model.samples import SampleSet

SHRINK_STEP = 0.02        # the grid of shrinkage factors α: 0, 0.02, ..., 1


def constant_network(network: TrunkNet, level: float) -> None:
    """Make ``network`` predict ``level`` everywhere: the output layer's weights zero, its bias
    the log-cost of ``level`` (the network, its card and its costmaps stay as they are)."""
    with torch.no_grad():
        network.body.dense2.weight.zero_()
        level_bias(network, network.architecture.raw_log_cost(level))


def level_bias(network: TrunkNet, z0: float) -> None:
    """The output layer's bias of a network whose log-cost is ``z0`` where its weights give 0:
    the first output (``CostNet``'s one, a ``FourierNet``'s a0) ``z0``, every other 0."""
    bias = network.body.dense2.bias
    bias.zero_()
    bias[0] = z0


def shrink_network(network: TrunkNet, level: float, alpha: float) -> None:
    """Pull ``network`` toward the constant ``level`` in log-cost: ``z → z₀ + α (z − z₀)`` with
    ``z₀`` the log-cost of ``level`` (α = 1 keeps it, α = 0 is :func:`constant_network`),
    folded into the output layer, so the artifact and its costmaps do it exactly."""
    if alpha == 0:
        constant_network(network, level)
        return
    z0 = network.architecture.raw_log_cost(level)
    with torch.no_grad():
        network.body.dense2.weight.mul_(alpha)
        network.body.dense2.bias.mul_(alpha)
        network.body.dense2.bias[0] += (1.0 - alpha) * z0


def unshrink_network(network: TrunkNet, level: float, alpha: float) -> None:
    """Undo :func:`shrink_network` (``z → z₀ + (z − z₀) / α``, α > 0): the network as its fit
    left it, before the fall-back — what the inner cross-validation scores a no-fall-back rule
    on from the same training (bench/floor_curve.py)."""
    if not alpha > 0:
        raise TerrexError(f"a shrink by α = {alpha} cannot be undone (α = 0 is the constant)")
    z0 = network.architecture.raw_log_cost(level)
    with torch.no_grad():
        network.body.dense2.bias[0] -= (1.0 - alpha) * z0
        network.body.dense2.weight.div_(alpha)
        network.body.dense2.bias.div_(alpha)


def fall_back(network: TrunkNet, train_samples: SampleSet, val_samples: SampleSet | None,
              rule: str = "constant") -> dict:
    """The recipe's fall-back toward the constant — the training samples' mean cost, predicted
    everywhere — decided on the validation samples. ``"constant"``: when the network's
    validation RMSE is not below the constant's, the network becomes that constant
    (:func:`constant_network`). ``"shrink"``: the network is pulled toward the constant by
    the factor α of :func:`shrink_network` with the lowest validation RMSE (grid of
    :data:`SHRINK_STEP`; the smallest of equals), α = 0 being the constant. Returns the card's
    ``training.fallback`` record (``used``: the model is the constant)."""
    if rule not in FALLBACKS:
        raise TerrexError(f"unknown fall-back {rule!r} (known: {', '.join(FALLBACKS)}, or none)")
    level = float(np.mean(train_samples.costs, dtype=np.float64))
    if val_samples is None or len(val_samples) == 0:
        return {"rule": rule, "used": False, "alpha": 1.0, "reason": "no validation samples", "level": level}
    network_rmse = scores(network, val_samples)["rmse"]
    constant_rmse = rmse(np.full(len(val_samples), level), val_samples.costs)
    if rule == "constant":
        alpha = 0.0 if not network_rmse < constant_rmse else 1.0
    else:
        z = torch.from_numpy(sample_predictions(network, val_samples, raw=True)).double()
        z0 = network.architecture.raw_log_cost(level)
        alphas = np.round(np.arange(0.0, 1.0 + SHRINK_STEP / 2, SHRINK_STEP), 6)
        errors = [rmse(network.architecture.adjust(z0 + a * (z - z0)).numpy(), val_samples.costs) for a in alphas]
        alpha = float(alphas[int(np.argmin(errors))])
    if alpha < 1.0:
        shrink_network(network, level, alpha)
    return {"rule": rule, "used": alpha == 0.0, "alpha": alpha, "level": level, "val_rmse_network": network_rmse,
            "val_rmse_constant": constant_rmse, "val_rmse_kept": scores(network, val_samples)["rmse"]}
