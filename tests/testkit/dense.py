"""Random models and maps for the costmap tests: untrained networks of any window, channels and
frame, maps with holes, every cell's index."""

from __future__ import annotations

import numpy as np
import torch

from costmodel.core.terrain_map import TerrainMap
from costmodel.model.artifact import make_card
from costmodel.model.cost_model import CostModel
from costmodel.model.features import feature_channels
from costmodel.model.network import CostNet, TrunkNet

RESOLUTION = 0.075


def randomise_statistics(net: TrunkNet) -> None:
    """Non-trivial batch-normalisation statistics, PReLU slopes and adapter weights, drawn from
    torch's generator, so that folding them into the convolutions is exercised."""
    with torch.no_grad():
        for module in net.modules():
            if isinstance(module, torch.nn.BatchNorm2d):
                module.running_mean.uniform_(-0.5, 0.5)
                module.running_var.uniform_(0.3, 2.0)
                module.weight.uniform_(0.5, 1.5)
                module.bias.uniform_(-0.3, 0.3)
            if isinstance(module, torch.nn.PReLU):
                module.weight.uniform_(-0.3, 0.6)
        if net.adapter is not None:
            net.adapter.weight.add_(0.3 * torch.randn_like(net.adapter.weight))
            net.adapter.bias.uniform_(-0.2, 0.2)


def adapter_lineage(features: list[str], adapter_from: list[str] | None) -> dict | None:
    """The card lineage of a network with a transfer adapter from ``adapter_from``'s features."""
    if adapter_from is None:
        return None
    return {"teacher": {"name": "teacher"}, "frozen_layers": 0,
            "adapter": {"from": feature_channels(adapter_from), "to": features}}


def random_model(channels: list[str], window: int, seed: int = 0, adapter_from: list[str] | None = None,
                 max_unknown_fraction: float = 0.25) -> CostModel:
    """An untrained network with non-trivial batch-normalisation statistics and PReLU slopes,
    so that folding them into the convolutions is exercised."""
    torch.manual_seed(seed)
    features = feature_channels(channels)
    net = (CostNet(features) if adapter_from is None
           else CostNet(features, adapter_from=feature_channels(adapter_from)))
    randomise_statistics(net)
    with torch.no_grad():
        net.body.dense2.bias.fill_(0.7)
    lineage = adapter_lineage(features, adapter_from)
    card = make_card(net, name="test", robot="scarab2", channels=adapter_from or channels, window=window,
                     resolution=RESOLUTION, cost_method="velocity", max_unknown_fraction=max_unknown_fraction,
                     lineage=lineage)
    return CostModel(net, card)

def random_map(shape: tuple[int, int], channels: list[str], seed: int = 0, holes: bool = True) -> TerrainMap:
    rng = np.random.default_rng(seed)
    layers = {"elevation": np.cumsum(rng.normal(0.0, 0.01, shape), axis=1).astype(np.float32) + 3.0}
    for name in channels:
        if name != "elevation":
            layers[name] = rng.normal(0.0, 20.0, shape).astype(np.float32)
    if holes:
        layers["elevation"][4:7, 10:13] = np.nan       # a 3 × 3 hole: windows over it are rejected
        layers["elevation"][shape[0] // 2, 2] = np.nan  # single unknown cells: filled
        if "a" in layers:
            layers["a"][shape[0] - 3, shape[1] // 3] = np.nan
    return TerrainMap(layers, RESOLUTION, origin_x=-1.0, origin_y=2.0)

def every_cell(terrain: TerrainMap) -> tuple[np.ndarray, np.ndarray]:
    rows, cols = np.meshgrid(np.arange(terrain.shape[0]), np.arange(terrain.shape[1]), indexing="ij")
    return rows.ravel(), cols.ravel()
