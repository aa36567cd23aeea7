"""Network input features, computed per cell corner from the map alone.

The regressor never sees raw elevations: adding a constant to every elevation of a map
(another datum, a drifting odometry frame) must not change a cost, while slopes must still
reach the network. Features therefore live on the *corner grid*: corner ``(i, j)`` is the
point shared by cells ``(i, j), (i, j+1), (i+1, j), (i+1, j+1)``; a map of ``H × W`` cells has
``(H-1) × (W-1)`` corners, and a window of ``w × w`` cells has ``(w-1) × (w-1)``. Every feature
of a corner is a function of its four cells only, so the features of a window computed from
the window's cells alone are exactly the features of the whole map at those corners: this is
what makes whole-map scoring (``costmodel.model.dense``) and per-window scoring the same function,
borders included.

With ``z00, z01, z10, z11`` the elevations of the four cells (first index: row, i.e. y;
second: column, i.e. x) and ``r`` the resolution in metres:

* ``elevation.dx  = ((z01 - z00) + (z11 - z10)) / (2 r)``  slope along x (dimensionless)
* ``elevation.dy  = ((z10 - z00) + (z11 - z01)) / (2 r)``  slope along y
* ``elevation.dxy = (z00 - z01 - z10 + z11) / (2 r)``       twist (curvature, roughness)

These three are the complete constant-free content of the four elevations. Any other layer
``L`` (colour ``a``, ``b``, or whatever a map carries) becomes ``L`` = the mean of the four
cells times a fixed scale (``a``, ``b``: 1/50, bringing Lab colour of natural terrain to about
unit range; other layers: 1). The scales are fixed rather than fitted to a dataset, so that
one feature means the same thing for every robot — a transfer adapter can be initialised by
feature name.

Unknown cells (NaN, or infinite) are filled at the feature level: a feature whose four cells include an
unknown one in its layer is 0 (flat, neutral colour). This is again a per-corner rule, so it
is the same in both scoring paths. Which windows are scored at all is decided separately
(``window_known_fraction`` and the model's ``max_unknown_fraction``).
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence

import numpy as np

from costmodel.core.errors import MapError
from costmodel.core.terrain_map import ELEVATION

FEATURES_ID = "terrex-corner-features-v1"
ELEVATION_FEATURES = ("dx", "dy", "dxy")
# elevation.relief (costmodel.model.derived, metres): 0.1 m of relief → 1
DEFAULT_SCALES: dict[str, float] = {"a": 0.02, "b": 0.02, "elevation.relief": 10.0}


def feature_channels(channels: Sequence[str]) -> list[str]:
    """Names of the feature channels for map layers ``channels``, in network input order.

    ``["elevation", "a", "b"]`` → ``["elevation.dx", "elevation.dy", "elevation.dxy", "a", "b"]``.
    """
    if len(set(channels)) != len(channels) or not channels:
        raise MapError(f"model channels must be a non-empty list of distinct layer names, got {list(channels)}")
    names: list[str] = []
    for channel in channels:
        if channel == ELEVATION:
            names += [f"{ELEVATION}.{suffix}" for suffix in ELEVATION_FEATURES]
        else:
            names.append(channel)
    return names


def normalisation(channels: Sequence[str], derived: Mapping[str, str] | None = None) -> dict:
    """The feature definition of ``channels`` as recorded in a model card; ``derived``: the
    channels computed from the map (``costmodel.model.derived``), recorded only when there are any
    (so a card without them is as before)."""
    norm = {
        "features": FEATURES_ID,
        "feature_channels": feature_channels(channels),
        "scales": {name: DEFAULT_SCALES.get(name, 1.0) for name in channels if name != ELEVATION},
    }
    return {**norm, "derived": dict(derived)} if derived else norm


def compute_features(cells: np.ndarray, channels: Sequence[str], resolution: float,
                     scales: Mapping[str, float] | None = None) -> np.ndarray:
    """Corner features of ``cells`` (``[..., C, h, w]`` float, layers ``channels``, NaN unknown).

    Returns float32 ``[..., Cf, h-1, w-1]`` with the channels of :func:`feature_channels`.
    Leading axes (e.g. a batch of windows) are kept.
    """
    cells = np.asarray(cells, dtype=np.float32)
    if cells.ndim < 3 or cells.shape[-3] != len(channels):
        raise MapError(f"expected [..., {len(channels)}, h, w] cells, got shape {cells.shape}")
    if cells.shape[-2] < 2 or cells.shape[-1] < 2:
        raise MapError(f"features need at least 2 × 2 cells, got {cells.shape[-2:]}")
    scales = dict(DEFAULT_SCALES if scales is None else scales)
    inv_2r = np.float32(0.5 / resolution)
    out: list[np.ndarray] = []
    for index, channel in enumerate(channels):
        z = cells[..., index, :, :]
        z00, z01 = z[..., :-1, :-1], z[..., :-1, 1:]
        z10, z11 = z[..., 1:, :-1], z[..., 1:, 1:]
        known = np.isfinite(z)
        unknown = ~(known[..., :-1, :-1] & known[..., :-1, 1:] & known[..., 1:, :-1] & known[..., 1:, 1:])
        if channel == ELEVATION:
            planes = [((z01 - z00) + (z11 - z10)) * inv_2r,
                      ((z10 - z00) + (z11 - z01)) * inv_2r,
                      ((z00 - z01) - (z10 - z11)) * inv_2r]
        else:
            planes = [((z00 + z01) + (z10 + z11)) * np.float32(0.25 * scales.get(channel, 1.0))]
        for plane in planes:
            plane[unknown] = 0.0
            out.append(plane)
    return np.stack(out, axis=-3).astype(np.float32, copy=False)


def unknown_cells(cells: np.ndarray) -> np.ndarray:
    """Boolean ``[..., h, w]``: cells unknown (NaN or infinite) in any layer of ``[..., C, h, w]``."""
    return ~np.isfinite(cells).all(axis=-3)
