"""Inputs outside the training range: cells whose window a model never saw the like of.

``train`` records, per feature channel, the smallest and largest value of the corner
features (``costmodel.model.features``) over its training windows (card ``training.feature_range``:
``{channel: [low, high]}``). A cell is **out of range** when any corner feature of its window
lies outside that interval: its cost is an extrapolation (the output saturates towards
``c_max`` or the floor rather than growing without bound, but nothing in the training data
says which). ``out_of_range`` flags every such cell of a map, the same cells ``costmap``
could score, in one pass: an integral image counts the outlying corners of every window.

A robot-frame model's features are taken on grids turned to each heading, where the slope
features mix (``dx`` along the heading is ``dx cos θ + dy sin θ`` of the map's): its cells are
checked on the map's features against the rotation-invariant bound, the slope magnitude
``sqrt(dx² + dy²)`` against the largest slope magnitude of its training range, and ``|dxy|``
against the largest training ``|dxy|`` (other layers as above). This flags only slopes and
twists larger than any seen at any heading; it misses an unseen combination of a seen slope
and a seen heading.
"""

from __future__ import annotations

import numpy as np

from costmodel.model.features import compute_features
from costmodel.model.samples import SampleSet, unknown_counts, window_start
from costmodel.core.terrain_map import TerrainMap


def feature_range(samples: SampleSet) -> dict[str, list[float]]:
    """``{channel: [min, max]}`` of the samples' corner features (the card's record)."""
    if len(samples) == 0:
        return {}
    low = samples.features.min(axis=(0, 2, 3))
    high = samples.features.max(axis=(0, 2, 3))
    return {name: [float(lo), float(hi)] for name, lo, hi in zip(samples.channels, low, high)}


def out_of_range(model, terrain: TerrainMap) -> np.ndarray | None:
    """Boolean ``[H, W]``: cells whose window (on the map) holds a corner feature outside the
    card's ``training.feature_range``; False where the window leaves the map. None for a card
    without the record (an untrained model's too)."""
    ranges = (model.card.get("training") or {}).get("feature_range")
    if not ranges:
        return None
    model.check_map(terrain)
    height, width = terrain.shape
    w = model.window
    out = np.zeros((height, width), dtype=bool)
    if height < w or width < w:
        return out
    features = compute_features(model.input_cells(terrain), model.channels, terrain.resolution, model.scales)
    names = model.card["normalisation"]["feature_channels"]
    outside = np.zeros(features.shape[1:], dtype=bool)
    rotating = model.window_frame == "robot"
    for index, name in enumerate(names):
        low, high = ranges[name]
        if rotating and name.endswith((".dx", ".dy")):
            continue
        if rotating and name.endswith(".dxy"):
            outside |= np.abs(features[index]) > max(abs(low), abs(high))
            continue
        outside |= (features[index] < low) | (features[index] > high)
    if rotating:
        for layer in {name.rsplit(".", 1)[0] for name in names if name.endswith(".dx")}:
            dx, dy = names.index(f"{layer}.dx"), names.index(f"{layer}.dy")
            bound = max(abs(v) for v in ranges[f"{layer}.dx"] + ranges[f"{layer}.dy"])
            outside |= np.hypot(features[dx], features[dy]) > bound
    flagged = unknown_counts(outside, w - 1) > 0
    r0 = -window_start(0, w)
    out[r0:r0 + flagged.shape[0], r0:r0 + flagged.shape[1]] = flagged
    return out
