"""Random heading-aware models (``terrex-fourier-v1``, untrained, with non-trivial statistics)
and rough maps with unknown cells, for the tests of the heading-aware model and its scoring."""

from __future__ import annotations

import numpy as np
import torch
from tests.testkit.dense import adapter_lineage, randomise_statistics

from costmodel.core.terrain_map import TerrainMap
from costmodel.model.artifact import make_card
from costmodel.model.features import feature_channels
from costmodel.model.fourier import FourierArchitecture, FourierNet
from costmodel.model.heading_model import HeadingModel

RESOLUTION = 0.075
CHANNELS = ["elevation", "a", "b"]


def random_heading_model(window: int = 14, harmonics: int = 4, reach: int = 3, seed: int = 0,
                         channels: list[str] = CHANNELS, adapter_from: list[str] | None = None,
                         headings: int | None = None, relief_readout: tuple[float, ...] = (),
                         relief_into: str = "dense2", relief_trunk: bool = True) -> HeadingModel:
    """An untrained network with non-trivial normalisation statistics, PReLU slopes and a head
    whose harmonics matter (costs vary several-fold with the heading); ``relief_readout``: its
    scales (metres; the channels must hold ``elevation.relief``), into ``relief_into``, the trunk
    reading the relief too unless ``relief_trunk`` is False."""
    torch.manual_seed(seed)
    features = feature_channels(channels)
    architecture = FourierArchitecture(harmonics=harmonics, reach=reach, relief_readout=relief_readout,
                                       relief_into=relief_into, relief_trunk=relief_trunk)
    net = FourierNet(features, architecture,
                     adapter_from=None if adapter_from is None else feature_channels(adapter_from))
    randomise_statistics(net)
    with torch.no_grad():
        net.body.dense2.weight.mul_(4.0)
        net.body.dense2.bias.fill_(0.5)
    lineage = adapter_lineage(features, adapter_from)
    card = make_card(net, name="heading-test", robot="scarab2", channels=adapter_from or channels, window=window,
                     resolution=RESOLUTION, cost_method="velocity", max_unknown_fraction=0.25, lineage=lineage,
                     headings=headings)
    return HeadingModel(net, card)


def random_map(shape: tuple[int, int], channels: list[str] = CHANNELS, seed: int = 0) -> TerrainMap:
    """A rough random-walk map with a block of unknown cells (windows over it are refused),
    scattered single unknown elevations (filled) and an unknown colour cell."""
    rng = np.random.default_rng(seed)
    layers = {"elevation": (np.cumsum(rng.normal(0.0, 0.01, shape), axis=1)
                            + 0.05 * rng.normal(size=shape)).astype(np.float32) + 3.0}
    for name in channels:
        if name != "elevation":
            layers[name] = rng.normal(0.0, 20.0, shape).astype(np.float32)
    layers["elevation"][20:28, 30:38] = np.nan
    layers["elevation"][rng.integers(0, shape[0], 12), rng.integers(0, shape[1], 12)] = np.nan
    if "a" in layers:
        layers["a"][shape[0] // 2, shape[1] // 3] = np.nan
    return TerrainMap(layers, RESOLUTION, origin_x=-2.3, origin_y=1.1)
