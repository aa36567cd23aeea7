"""Derived map layers: inputs a model computes from the map's own elevation over the **whole map**,
before any window is cut, and then reads like any other layer (``costmodel.model.features``).

A card names a derived layer among its ``channels`` and records its definition in
``normalisation.derived`` (``{name: definition id}``, absent from older cards, which read every
channel from the map as before); a map never needs to carry it, and a layer of that name on a map
is ignored — the model computes its own. A training derives every channel named in
:data:`DERIVED` (those names are reserved). One so far:

* ``elevation.relief`` (:data:`RELIEF_ID`, ``terrex-relief-v1``): the local relief, metres — the
  max − min, over a disk of radius :data:`RELIEF_RADIUS_M`, of the elevation less its Gaussian
  smooth of σ :data:`RELIEF_DETREND_M` (so a plain slope has none, a riser's edge its height). It
  is what a leg meets where it steps: the relief that scarab2's walking speed falls with
  (docs/model.md "The floor", rounds 13-14), which a network does not build from the corner
  slopes of a few flights. Unknown cells (non-finite elevation) take the nearest known cell's
  elevation for the filters (``heading_features.fill_unknown``, the linear baseline's rule) and
  are unknown (NaN) in the layer, so the corner features and the unknown-cell rule treat them as
  they treat the elevation's. Borders replicate the edge (``mode="nearest"``).

Because the layer is a function of the whole map, a window's features are the whole map's at its
corners (not the window's cells' alone): every scoring path — a single pose, the dense costmap and
its tiles, the training's windows and crops — cuts its windows from the one layer made here per
map, so they stay one function. The metres are fixed (not the robot's), so the layer means the
same for every robot; it reads the observed map only.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence

import numpy as np
from scipy import ndimage

from costmodel.core.terrain_map import ELEVATION, TerrainMap
from costmodel.model.heading_features import fill_unknown

RELIEF = f"{ELEVATION}.relief"
RELIEF_ID = "terrex-relief-v1"
RELIEF_RADIUS_M = 0.15      # a leg's reach (scarab2's); 2 cells at 0.075 m
RELIEF_DETREND_M = 0.3      # the slope removed at twice the reach
DERIVED = {RELIEF: RELIEF_ID}


def derived_of(channels: Sequence[str]) -> dict[str, str]:
    """The card's ``normalisation.derived`` of ``channels``: each derived channel's definition id."""
    return {name: DERIVED[name] for name in channels if name in DERIVED}


def missing_layers(terrain: TerrainMap, channels: Sequence[str], derived: Mapping[str, str]) -> list[str]:
    """The layers of ``channels`` that ``terrain`` lacks and cannot derive (``derived``: the card's
    derived channels; each needs the elevation)."""
    return [name for name in channels if (ELEVATION if name in derived else name) not in terrain.layers]


def relief_layer(elevation: np.ndarray, resolution: float) -> np.ndarray:
    """``elevation.relief`` of an elevation grid ``[H, W]`` (metres, NaN unknown) at ``resolution``
    m per cell: float32 ``[H, W]``, metres, NaN where the elevation is unknown (module docstring)."""
    z = np.asarray(elevation, dtype=np.float64)
    filled = fill_unknown(z)
    residual = filled - ndimage.gaussian_filter(filled, RELIEF_DETREND_M / resolution, mode="nearest")
    radius = RELIEF_RADIUS_M / resolution
    r = max(int(np.floor(radius)), 1)
    yy, xx = np.mgrid[-r:r + 1, -r:r + 1]
    disk = xx * xx + yy * yy <= max(radius, 1.0) ** 2
    relief = (ndimage.maximum_filter(residual, footprint=disk, mode="nearest")
              - ndimage.minimum_filter(residual, footprint=disk, mode="nearest"))
    return np.where(np.isfinite(z), relief, np.nan).astype(np.float32)


def model_stack(terrain: TerrainMap, channels: Sequence[str], derived: Mapping[str, str]) -> np.ndarray:
    """``terrain.stack(channels)`` with each channel of ``derived`` (the card's, or
    :func:`derived_of` a training's channels) computed from the map's elevation: float32
    ``[C, H, W]``, what every scoring and sampling path cuts its windows from."""
    if not any(name in derived for name in channels):
        return terrain.stack(channels)
    relief = relief_layer(terrain.layer(ELEVATION), terrain.resolution)
    return np.stack([relief if name in derived else terrain.layer(name) for name in channels])


def check_derived(derived: object, channels: Sequence[str]) -> dict[str, str]:
    """A card's ``normalisation.derived`` checked: a dict of its channels to known definition ids
    (:data:`DERIVED`); a clear ``ValueError`` naming what does not fit."""
    if not isinstance(derived, dict) or not all(
            name in channels and DERIVED.get(name) == value for name, value in derived.items()):
        raise ValueError(f"normalisation.derived must map channels among {', '.join(DERIVED)} to their "
                         f"definitions ({', '.join(f'{k}: {v}' for k, v in DERIVED.items())}), got {derived!r}")
    return dict(derived)
