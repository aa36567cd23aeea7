"""Random traversability classifiers (untrained networks whose P spans (0, 1)) and stacks of
chosen weights, for the tests of ``costmodel.model.stacked``."""

from __future__ import annotations

import torch
from tests.testkit.dense import randomise_statistics

from costmodel.core.robots import get_robot
from costmodel.core.traversability import TRAVERSABLE
from costmodel.model.artifact import make_card
from costmodel.model.cost_model import CostModel
from costmodel.model.features import feature_channels
from costmodel.model.fourier import FourierArchitecture, FourierNet
from costmodel.model.heading_features import FEATURES
from costmodel.model.heading_model import HeadingModel
from costmodel.model.linear_head import LinearHead
from costmodel.model.members import combine
from costmodel.model.network import Architecture, CostNet
from costmodel.model.stacked import StackHead

CHANNELS = ["elevation", "a", "b"]
RESOLUTION = 0.075


def random_classifier(kind: str = "fourier", *, members: int = 1, frame: str = "map",
                      seed: int = 0) -> CostModel | HeadingModel:
    """A ``terrex-fourier-v1`` (``kind`` "fourier") or ``terrex-cnn-v1`` (``"cnn"``, map or robot
    ``frame``) classifier of scarab2, P = tanh(exp(z)) in (0, 1); ``members`` > 1: an ensemble."""
    models = []
    for k in range(members):
        torch.manual_seed(seed + k)
        features = feature_channels(CHANNELS)
        net = (FourierNet(features, FourierArchitecture(c_max=1.0)) if kind == "fourier"
               else CostNet(features, Architecture(c_max=1.0)))
        randomise_statistics(net)
        with torch.no_grad():
            net.body.dense2.bias.fill_(-1.0)     # P around 0.3, the model's extremes both in play
        window = 14 if kind == "fourier" else 8
        card = make_card(net, name="stack-test", robot="scarab2", channels=CHANNELS, window=window,
                         resolution=RESOLUTION, cost_method=TRAVERSABLE, max_unknown_fraction=0.25,
                         window_frame=frame, window_ahead=2 if frame == "robot" else 0,
                         training={"calibration": {"method": "platt", "temperature": 1.0, "shift": 0.0}},
                         headings=8 if kind == "fourier" or frame == "robot" else None)
        models.append((HeadingModel if kind == "fourier" else CostModel)(net, card))
    return models[0] if members == 1 else combine(models, seeds=list(range(seed, seed + members)))


def stack_head(weights: dict[str, float], score_weight: float = 1.3, intercept: float = -0.4) -> StackHead:
    """A stack of scarab2's footprint weighing the named features (the others 0)."""
    linear = tuple(float(weights.get(name, 0.0)) for name in FEATURES)
    return StackHead(score_weight, LinearHead(linear, intercept, 0.0, get_robot("scarab2").footprint))
