"""Seeded untrained models for the benchmarks (timing does not depend on the weights), each
with its card: the thesis network, a robot's heading-aware ``terrex-fourier-v1`` model and its
``terrex-residual-v1`` one."""

from __future__ import annotations

import torch

from costmodel.model.artifact import make_card
from costmodel.model.cost_model import CostModel
from costmodel.model.features import feature_channels
from costmodel.model.network import CostNet


def untrained_model(robot: str, channels: list[str], window: int, frame: str = "map", ahead: int = 0,
                    headings: int | None = None) -> CostModel:
    """A seeded untrained network (timing does not depend on the weights) with its card."""
    torch.manual_seed(0)
    net = CostNet(feature_channels(channels))
    card = make_card(net, name=f"bench-{robot}", robot=robot, channels=channels, window=window,
                     resolution=0.075, cost_method="velocity", max_unknown_fraction=0.25,
                     window_frame=frame, window_ahead=ahead, headings=headings)
    return CostModel(net, card)


def heading_model(robot: str, channels: list[str] | None = None):
    """A seeded untrained ``terrex-fourier-v1`` model with ``robot``'s heading-aware design
    (window, harmonics, reach: ``costmodel.model.fourier.heading_design``) and its card."""
    from costmodel.core.robots import get_robot
    from costmodel.model.fourier import FourierNet, heading_design
    from costmodel.model.heading_model import HeadingModel

    profile = get_robot(robot)
    channels = list(profile.channels) if channels is None else channels
    window, architecture = heading_design(profile)
    torch.manual_seed(0)
    net = FourierNet(feature_channels(channels), architecture)
    card = make_card(net, name=f"bench-{robot}-heading", robot=robot, channels=channels, window=window,
                     resolution=profile.resolution, cost_method=profile.cost_methods[0], max_unknown_fraction=0.25)
    return HeadingModel(net, card)


def residual_model(robot: str = "spot"):
    """A seeded untrained ``terrex-residual-v1`` model with ``robot``'s map-frame window and
    footprint (timing does not depend on the weights: the linear part's are all 1)."""
    from costmodel.core.robots import get_robot
    from costmodel.model.heading_features import FEATURES
    from costmodel.model.linear_head import LinearHead
    from costmodel.model.residual import ResidualModel, residual_card

    profile = get_robot(robot)
    base = untrained_model(robot, list(profile.channels), profile.window)
    head = LinearHead((1.0,) * len(FEATURES), 1.0, 1.0, profile.footprint)
    return ResidualModel(base.network, residual_card(base.card, head, 16))
