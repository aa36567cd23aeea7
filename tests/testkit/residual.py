"""Random ``terrex-residual-v1`` models (an untrained ``terrex-cnn-v1`` network with non-trivial
statistics over a linear part whose heading terms matter), for the tests of the residual model."""

from __future__ import annotations

import numpy as np
import torch
from tests.testkit.dense import randomise_statistics

from costmodel.model.artifact import make_card
from costmodel.model.features import feature_channels
from costmodel.model.heading_features import FEATURES
from costmodel.model.linear_head import LinearHead
from costmodel.model.network import CostNet
from costmodel.model.residual import ResidualModel, residual_card

RESOLUTION = 0.075
SPOT_FOOTPRINT = (1.1, 0.5)


def random_head(seed: int = 0, level: float = 1.2) -> LinearHead:
    """A linear part of weights that make the cost vary with the heading on a rough map."""
    weights = np.random.default_rng(seed).uniform(0.5, 3.0, len(FEATURES))
    return LinearHead(tuple(float(w) for w in weights), 1.0, level, SPOT_FOOTPRINT)


def random_residual_model(window: int = 16, seed: int = 0, headings: int = 16,
                          head: LinearHead | None = None) -> ResidualModel:
    """A seeded untrained spot-like model (elevation only, ``window`` cells) and its card."""
    torch.manual_seed(seed)
    net = CostNet(feature_channels(["elevation"]))
    randomise_statistics(net)
    card = make_card(net, name="residual-test", robot="spot", channels=["elevation"], window=window,
                     resolution=RESOLUTION, cost_method="angle", max_unknown_fraction=0.25)
    return ResidualModel(net, residual_card(card, head or random_head(seed), headings))
