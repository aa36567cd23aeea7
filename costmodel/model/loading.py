"""Loading a model directory of any architecture: the one place that knows them all, so that each
model class (``CostModel``, ``HeadingModel``, ``ResidualModel``, which holds a ``CostModel``, and
``StackedClassifier``, which holds either of the first two) needs none of the others."""

from __future__ import annotations

import os

from costmodel.model.artifact import read_network
from costmodel.model.cost_model import CostModel
from costmodel.model.fourier import FOURIER_ID
from costmodel.model.heading_model import HeadingModel
from costmodel.model.linear_head import RESIDUAL_ID
from costmodel.model.network import ARCHITECTURE_ID
from costmodel.model.residual import ResidualModel
from costmodel.model.stacked import StackedClassifier


def load_model(path: str | os.PathLike) -> CostModel | HeadingModel | ResidualModel | StackedClassifier:
    """The model in directory ``path`` (``model.safetensors`` + ``card.json``), validated: a
    :class:`CostModel` for a ``terrex-cnn-v1`` card, a :class:`HeadingModel` for a
    ``terrex-fourier-v1`` one, a :class:`ResidualModel` for a ``terrex-residual-v1`` one; a
    :class:`StackedClassifier` for a classifier's card with a ``stack`` block (its calibration)."""
    network, card = read_network(path, (ARCHITECTURE_ID, FOURIER_ID, RESIDUAL_ID))
    if "stack" in card:
        return StackedClassifier(network, card)
    if card["architecture"]["id"] == ARCHITECTURE_ID:       # a CostNet, or an ensemble of them
        return CostModel(network, card)
    if card["architecture"]["id"] == RESIDUAL_ID:
        return ResidualModel(network, card)
    return HeadingModel(network, card)
