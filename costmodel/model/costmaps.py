"""Costmaps to plan on, from any model: a trained one (``costmodel.load_model``) or a built-in one
(``builtin:geometric``), with every heading bin of a heading-aware model and its σ when it has
one — what ``planner.plan`` takes (``costmap``, ``sigma``).
"""

from __future__ import annotations

import os
from dataclasses import dataclass

import numpy as np

from costmodel.core.errors import TerrexError
from costmodel.core.terrain_map import TerrainMap


@dataclass(frozen=True)
class PlanningCostmap:
    """``mean`` float32 ``[H, W]`` or ``[K, H, W]``; ``sigma`` of the same shape or None when the
    model gives no uncertainty."""

    mean: np.ndarray
    sigma: np.ndarray | None


def resolve_model(reference: str | os.PathLike, robot: str | None = None):
    """A model from a reference: ``builtin:geometric`` (needs ``robot``) or a model directory.
    With ``robot`` given, a trained model must be that robot's."""
    from costmodel.model.geometric import builtin_model, is_builtin

    text = os.fspath(reference)
    if is_builtin(text):
        if robot is None:
            raise TerrexError(f"{text} is built for a robot: name it (--robot scarab2, spot or pioneer3at)")
        return builtin_model(text, robot)
    from costmodel.model.cost_model import load_model

    model = load_model(text)
    if robot is not None and model.robot != robot:
        raise TerrexError(f"model {model.name!r} is for {model.robot!r}, not {robot!r}")
    return model


def planning_costmap(model, terrain: TerrainMap, *, device: str | None = None) -> PlanningCostmap:
    """The costmap of ``terrain`` to plan on: every heading bin (``heading="all"``) when the
    model is heading-aware (``model.headings`` is K), and its σ when it has one. A trained model
    (:class:`~costmodel.model.cost_model.CostModel`) gives its mean and an ensemble's σ from one
    pass of its networks (``costmap_layers``); a model without ``costmap_layers`` (the built-in
    geometric one) gives its mean, σ None."""
    heading = "all" if getattr(model, "headings", None) else "min"
    if hasattr(model, "costmap_layers"):
        layers = model.costmap_layers(terrain, heading=heading, device=device)
        return PlanningCostmap(mean=layers["mean"], sigma=layers["sigma"])
    return PlanningCostmap(mean=model.costmap(terrain, heading=heading, device=device), sigma=None)
