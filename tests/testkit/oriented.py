"""An untrained robot-frame (oriented) model for the oriented-costmap tests."""

from __future__ import annotations

import torch

from costmodel.model.artifact import make_card
from costmodel.model.cost_model import CostModel
from costmodel.model.features import feature_channels
from costmodel.model.network import CostNet
from tests.testkit.dense import RESOLUTION


def oriented_model(channels: list[str], window: int, *, frame: str = "robot", ahead: int = 0,
                   headings: int | None = None, seed: int = 0, network: CostNet | None = None) -> CostModel:
    """An untrained network with non-trivial batch-normalisation statistics (as in test_dense)."""
    if network is None:
        torch.manual_seed(seed)
        network = CostNet(feature_channels(channels))
        with torch.no_grad():
            for module in network.modules():
                if isinstance(module, torch.nn.BatchNorm2d):
                    module.running_mean.uniform_(-0.5, 0.5)
                    module.running_var.uniform_(0.3, 2.0)
                if isinstance(module, torch.nn.PReLU):
                    module.weight.uniform_(-0.3, 0.6)
            network.body.dense2.bias.fill_(0.7)
    card = make_card(network, name="oriented", robot="scarab2", channels=channels, window=window,
                     resolution=RESOLUTION, cost_method="velocity", max_unknown_fraction=0.25,
                     window_frame=frame, window_ahead=ahead, headings=headings)
    return CostModel(network, card)
