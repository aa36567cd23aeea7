"""A ``terrex-residual-v1`` cost model: a map-frame ``terrex-cnn-v1`` network trained on the residual
of a heading-aware linear fit, scored as ``w · f(cell, θ) + b + net(window) − level``.

``f`` are the heading-aware geometric features (``costmodel.model.heading_features``), ``w``,
``b`` and ``level`` the fitted linear part, data in the card (``costmodel.model.linear_head``);
``net`` is the network's cost of the cell's map-frame window, the same in every heading. So a
costmap of K heading bins is one pass of the network (``CostModel``'s dense scorer) plus the
features' few multiply-adds per cell and bin, and bin ``k`` equals ``score_cells`` at yaw
``2πk/K`` (to 1e-4 relative, tested). NaN where the network's window rule leaves a cell
unscored (off the map, too many unknown cells): a cell has a cost in every bin or in none.

An ensemble's members share the linear part (it is fitted on the runs the training was given,
the same for every member: ``costmodel.learn.residual``); its ``"mean"`` is the linear part plus
the members' mean network cost minus the level, its ``"sigma"`` the members' σ, which does not
depend on the heading (the same in every bin). Selections as for ``CostModel.costmap``:
``"min"`` (per cell the least-cost bin, ``[H, W]``, kept inside the kernel: one map, never K),
a bin ``k``, ``"all"`` (``[K, H, W]``, checked against the output budget first).
"""

from __future__ import annotations

import copy
import os
from collections.abc import Sequence
from pathlib import Path

import numpy as np

from costmodel.core.errors import ModelError
from costmodel.core.terrain_map import TerrainMap
from costmodel.model.artifact import load_network, read_network, write_artifact
from costmodel.model.card_checks import ARCHITECTURES, validate_card
from costmodel.model.card_view import MapFrameHeadingView
from costmodel.model.cost_model import CostModel
from costmodel.model.torch_threads import map_single_threaded
from costmodel.model.ensemble import EnsembleNet
from costmodel.model.linear_head import RESIDUAL_ID, LinearHead
from costmodel.model.network import ARCHITECTURE_ID, CostNet
from costmodel.model.oriented import bin_heading, costmap_request


def network_card(card: dict) -> dict:
    """The ``terrex-cnn-v1`` card of a residual card's network (no linear block, one bin)."""
    architecture = {"id": ARCHITECTURE_ID, "layers": card["architecture"]["layers"],
                    "output": ARCHITECTURES[ARCHITECTURE_ID][2]}
    return {**card, "architecture": architecture, "headings": 1}


def residual_card(card: dict, head: LinearHead, headings: int) -> dict:
    """A ``terrex-cnn-v1`` network's card made the card of its residual model with ``head``."""
    architecture = {**card["architecture"], "id": RESIDUAL_ID, "output": ARCHITECTURES[RESIDUAL_ID][2],
                    "linear": head.to_dict()}
    return validate_card({**card, "architecture": architecture, "headings": headings})


class ResidualModel(MapFrameHeadingView):
    """A ``terrex-cnn-v1`` network (or an ensemble of them) over a linear part, and its card
    (docs/model.md, "The residual regressor"); the card's fields as :class:`~costmodel.model.card_view.MapFrameHeadingView` reads them."""

    def __init__(self, network: CostNet | EnsembleNet, card: dict) -> None:
        card = validate_card(copy.deepcopy(card))
        if card["architecture"]["id"] != RESIDUAL_ID:
            raise ModelError(f"a ResidualModel holds a {RESIDUAL_ID} card, not {card['architecture']['id']!r}")
        self.head = LinearHead.from_card(card)
        self.network = network.eval()
        self.net_model = CostModel(network, network_card(card))   # the network alone: map frame, one bin
        self._card = card

    @property
    def members(self) -> int:
        """Networks in the model: the ensemble's size, 1 for a single network."""
        return self.net_model.members

    @property
    def layer_names(self) -> tuple[str, ...]:
        """``"mean"`` (the cost) and an ensemble's ``"sigma"``."""
        return self.net_model.layer_names

    def score_cells(self, terrain: TerrainMap, rows: np.ndarray, cols: np.ndarray,
                    yaw: np.ndarray | float | None = None) -> np.ndarray:
        """Cost of each cell ``(rows[k], cols[k])`` at heading ``yaw`` (radians counter-clockwise
        from +x, one per cell or one for all; continuous; required): the network on the cell's
        window alone plus the linear part at the cell and yaw, float32 ``[N]``, NaN where the
        window cannot be scored."""
        if yaw is None:
            raise ModelError(f"model {self.name!r} is heading-aware: score_cells needs the yaw")
        net = self.net_model.score_cells(terrain, rows, cols)        # checks the map, rows and cols
        try:
            yaw = np.broadcast_to(np.asarray(yaw, dtype=np.float64), net.shape)
        except ValueError:
            raise ModelError(f"yaw must be one heading or one per cell ({net.size}), got shape "
                             f"{np.shape(yaw)}") from None
        if not np.isfinite(yaw).all():
            raise ModelError("yaw must be finite radians")
        out = np.full(net.shape, np.nan, dtype=np.float32)
        scored = np.flatnonzero(np.isfinite(net))
        if scored.size:
            linear = self.head.at(self.head.fields(terrain), np.asarray(rows)[scored], np.asarray(cols)[scored],
                                  yaw[scored])
            out[scored] = _combined(linear.astype(np.float32), net[scored], self.head.level)
        return out

    def costmap(self, terrain: TerrainMap, *, heading: str | int = "min", layer: str = "mean",
                headings: int | None = None, device: str | None = None) -> np.ndarray:
        """Cost of every cell (float32, NaN where not scored) for K heading bins (``headings``,
        default the card's): ``"min"`` ``[H, W]``, a bin ``k`` ``[H, W]``, ``"all"`` ``[K, H, W]``;
        ``layer`` ``"mean"`` or an ensemble's ``"sigma"``; ``device`` the network's torch device."""
        return self.costmap_layers(terrain, heading=heading, layers=(layer,), headings=headings,
                                   device=device)[layer]

    def costmap_layers(self, terrain: TerrainMap, *, heading: str | int = "min", layers: Sequence[str] | None = None,
                       headings: int | None = None, device: str | None = None) -> dict[str, np.ndarray]:
        """The ``layers`` of :meth:`costmap` by name, from one pass of the network(s)."""
        names, count, bins = costmap_request(self, terrain, heading, layers, headings)
        sigma = "sigma" in names
        net = self.net_model.costmap_layers(terrain, layers=("mean", "sigma") if sigma else ("mean",), device=device)
        mean = linear_bins(self.head, terrain, [bin_heading(k, count) for k in bins],
                           _offset(net["mean"], self.head.level), least=heading == "min")
        selected = {"mean": mean if heading == "all" else mean[0]}
        if sigma:   # the members' σ: the same in every bin
            selected["sigma"] = np.repeat(net["sigma"][None], len(bins), axis=0) if heading == "all" else net["sigma"]
        return {name: selected[name] for name in names}

    def save(self, directory: str | os.PathLike) -> Path:
        """Write ``directory/model.safetensors`` and ``directory/card.json``; returns the directory."""
        path, self._card = write_artifact(directory, self.network, self._card)
        return path

    @classmethod
    def from_bytes(cls, weights: bytes, card: dict) -> ResidualModel:
        """A model from safetensors bytes and a card dict, validated as ``costmodel.load_model`` does."""
        network, card = load_network(weights, card, (RESIDUAL_ID,))
        return cls(network, card)


def linear_bins(head: LinearHead, terrain: TerrainMap, headings: list[float], offset: np.ndarray | None = None,
                least: bool = False) -> np.ndarray:
    """``head``'s linear part at ``headings`` (radians) plus ``offset`` (float32 ``[H, W]``, e.g. the
    network's cost minus the level; None: nothing added), ``[K, H, W]`` or with ``least`` the least
    over them ``[1, H, W]``: the fields, then the bins, each in bands of rows as single-threaded
    tasks over torch's threads (``costmodel.model.torch_threads.map_single_threaded``)."""
    fields = head.fields(terrain, map_bands=map_single_threaded, bands=_threads())
    height, width = terrain.shape
    out = np.empty((1 if least else len(headings), height, width), dtype=np.float32)
    step = max(1, -(-height // (4 * _threads())))
    angles = np.asarray(headings, dtype=np.float64)

    def band(start: int) -> None:
        stop = min(height, start + step)
        head.bins(fields, angles, offset=offset, least=least, rows=(start, stop), out=out[:, start:stop])

    map_single_threaded(band, list(range(0, height, step)))
    return out


def load_residual_model(path: str | os.PathLike) -> ResidualModel:
    """The ``terrex-residual-v1`` model in directory ``path``, validated (``costmodel.model.artifact``)."""
    network, card = read_network(path, (RESIDUAL_ID,))
    return ResidualModel(network, card)


def _offset(net: np.ndarray, level: float) -> np.ndarray:
    """``net − level`` in float32 (NaN where the network is): what the linear part is added to."""
    return (net - np.float32(level)).astype(np.float32)


def _combined(linear: np.ndarray, net: np.ndarray, level: float) -> np.ndarray:
    """``linear + (net − level)`` in float32, as the costmap's kernel adds them."""
    return (linear + _offset(net, level)).astype(np.float32)


def _threads() -> int:
    import torch

    return torch.get_num_threads()
