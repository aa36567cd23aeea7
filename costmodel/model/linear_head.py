"""The linear part of a ``terrex-residual-v1`` model: ``w · f(cell, θ) + b`` over the heading-aware
geometric features (``costmodel.model.heading_features``), and the level the network's residual
is shifted by. Stored as **data** in the card's ``architecture.linear`` block (numbers, never
code), bounded and checked here before anything is built (``costmodel.model.card_checks``).

``architecture.linear`` = ``{"features": "terrex-heading-features-v1", "names": [the nine
feature names], "weights": [9 numbers], "intercept": b, "level": level, "footprint": [length,
width] metres}``: a prediction is ``w · f + b + net − level`` (``costmodel.model.residual``).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from costmodel.core.errors import ModelError
from costmodel.core.terrain_map import TerrainMap
from costmodel.model.heading_features import (FEATURES, HEADING_FEATURES_ID, FeatureFields, dense_linear,
                                              feature_fields, linear_value, pose_features)

RESIDUAL_ID = "terrex-residual-v1"
RESIDUAL_OUTPUT = "w.f(cell,heading) + b + c_max*tanh(exp(z)/c_max) - level"
MAX_COEFFICIENT = 1e6      # |weights|, |intercept|, |level|
MAX_FOOTPRINT_M = 100.0


@dataclass(frozen=True)
class LinearHead:
    """``w · f(cell, θ) + b`` (cost units; ``f`` of a robot of ``footprint`` metres) and the
    ``level`` (the training poses' mean cost) the network's residual was shifted by."""

    weights: tuple[float, ...]
    intercept: float
    level: float
    footprint: tuple[float, float]

    @classmethod
    def from_card(cls, card: dict) -> LinearHead:
        """The head a card's ``architecture.linear`` declares; a clear ModelError for anything that
        does not fit (module docstring)."""
        block = card["architecture"].get("linear")
        if not isinstance(block, dict):
            raise ModelError(f"a {RESIDUAL_ID} card's architecture needs a linear block (its fitted linear part)")
        if block.get("features") != HEADING_FEATURES_ID or block.get("names") != list(FEATURES):
            raise ModelError(f"model card architecture.linear must use the features {HEADING_FEATURES_ID!r} "
                             f"named {list(FEATURES)}")
        weights, footprint = block.get("weights"), block.get("footprint")
        if not isinstance(weights, list) or len(weights) != len(FEATURES) or not all(map(_bounded, weights)):
            raise ModelError(f"model card architecture.linear.weights must be {len(FEATURES)} finite numbers "
                             f"within ±{MAX_COEFFICIENT:g}")
        for key in ("intercept", "level"):
            if not _bounded(block.get(key)):
                raise ModelError(f"model card architecture.linear.{key} must be a finite number within "
                                 f"±{MAX_COEFFICIENT:g}")
        if (not isinstance(footprint, list) or len(footprint) != 2
                or not all(_bounded(v) and 0 < v <= MAX_FOOTPRINT_M for v in footprint)):
            raise ModelError(f"model card architecture.linear.footprint must be [length, width] metres in "
                             f"(0, {MAX_FOOTPRINT_M:g}]")
        return cls(tuple(float(v) for v in weights), float(block["intercept"]), float(block["level"]),
                   (float(footprint[0]), float(footprint[1])))

    def to_dict(self) -> dict:
        """The card's ``architecture.linear`` block."""
        return {"features": HEADING_FEATURES_ID, "names": list(FEATURES), "weights": list(self.weights),
                "intercept": self.intercept, "level": self.level, "footprint": list(self.footprint)}

    def fields(self, terrain: TerrainMap, **options) -> FeatureFields:
        """The map-frame fields of ``terrain`` the features are read from (once per map;
        ``options``: those of :func:`~costmodel.model.heading_features.feature_fields`)."""
        return feature_fields(terrain, self.footprint, **options)

    def at(self, fields: FeatureFields, rows: np.ndarray, cols: np.ndarray, yaw: np.ndarray | float) -> np.ndarray:
        """``w · f + b`` of cells on the map at headings ``yaw`` (radians): float64 ``[N]``."""
        return linear_value(pose_features(fields, rows, cols, yaw), np.asarray(self.weights), self.intercept)

    def bins(self, fields: FeatureFields, headings: np.ndarray, **options) -> np.ndarray:
        """``w · f + b`` of every cell at each of ``headings`` (radians): float32 ``[K, H, W]``
        (``options``: those of :func:`~costmodel.model.heading_features.dense_linear`)."""
        return dense_linear(fields, headings, np.asarray(self.weights), self.intercept, **options)


def _bounded(value: object) -> bool:
    return (isinstance(value, (int, float)) and not isinstance(value, bool) and math.isfinite(value)
            and abs(value) <= MAX_COEFFICIENT)
