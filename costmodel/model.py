"""A trained cost model: its network and card, and the two ways of scoring a map with it.

``score_cells`` is the reference semantics: each listed cell's window is cut from the map,
its features computed from those cells alone, and the regressor run on it. ``costmap`` scores
every cell of a map at once (``costmodel.dense``) and equals ``score_cells`` on every cell to
1e-4 relative. Both give NaN where the window leaves the map or holds more than the card's
``max_unknown_fraction`` of unknown cells (centre convention: ``costmodel.samples``).
"""

from __future__ import annotations

import copy
import os
from pathlib import Path

import numpy as np
import torch

from costmodel.artifact import network_from_bytes, read_artifact, validate_card, write_artifact
from costmodel.dense import DenseScorer, map_single_threaded
from costmodel.ensemble import EnsembleNet
from costmodel.ensemble import sigma as ensemble_sigma
from costmodel.errors import ModelError
from costmodel.features import compute_features, unknown_cells
from costmodel.network import CostNet
from costmodel.samples import cell_windows, max_unknown_cells, unknown_counts, window_start, windows_on_map
from costmodel.terrain_map import TerrainMap

# A map's resolution may differ from the card's by this fraction (float round-off of
# importers, not a different grid: a 1 % change would shift a 16-cell window by 0.16 cells).
RESOLUTION_TOLERANCE = 1e-3
SCORE_BATCH = 4096         # windows cut out and featurised at a time by score_cells
# corner positions per forward call (per worker thread): ~500 windows of 8 cells, ~110 of 16,
# small enough to stay in cache (measured: 4096 windows per call were 2x slower for w = 16)
PREDICT_POSITIONS = 24576


class CostModel:
    """A network and the card that describes it (see docs/model.md)."""

    def __init__(self, network: CostNet, card: dict) -> None:
        self.network = network.eval()
        self._card = validate_card(copy.deepcopy(card))

    @property
    def card(self) -> dict:
        """The model card (a copy)."""
        return copy.deepcopy(self._card)

    @property
    def name(self) -> str:
        return self._card["name"]

    @property
    def robot(self) -> str:
        return self._card["robot"]

    @property
    def channels(self) -> list[str]:
        """Map layers the model reads, in input order."""
        return list(self._card["channels"])

    @property
    def window(self) -> int:
        """Window width in cells."""
        return self._card["window"]

    @property
    def resolution(self) -> float:
        """Cell size in metres of the maps the model was trained on."""
        return self._card["resolution"]

    @property
    def cost_method(self) -> str:
        return self._card["cost_method"]

    @property
    def max_unknown_fraction(self) -> float:
        return self._card["max_unknown_fraction"]

    @property
    def scales(self) -> dict[str, float]:
        """Fixed scales of the non-elevation feature channels (card ``normalisation.scales``)."""
        return dict(self._card["normalisation"]["scales"])

    def check_map(self, terrain: TerrainMap) -> None:
        """Raise ModelError naming what does not fit: missing channels or another resolution."""
        missing = [name for name in self.channels if name not in terrain.layers]
        if missing:
            raise ModelError(f"model {self.name!r} needs map layer(s) {', '.join(missing)}; "
                             f"the map has {', '.join(terrain.channels)}")
        if abs(terrain.resolution - self.resolution) > RESOLUTION_TOLERANCE * self.resolution:
            raise ModelError(f"map resolution {terrain.resolution:g} m does not fit model {self.name!r}, "
                             f"trained at {self.resolution:g} m per cell (resample the map)")

    def predict(self, features: np.ndarray) -> np.ndarray:
        """Costs of windows given as corner features ``[N, C_in, w-1, w-1]`` (float32 ``[N]``),
        batches spread over torch's threads as in ``costmodel.dense.map_single_threaded``."""
        out = np.empty(features.shape[0], dtype=np.float32)
        self.network.eval()
        per_call = max(1, PREDICT_POSITIONS // (features.shape[-1] * features.shape[-2]))

        def score(start: int) -> None:
            batch = torch.from_numpy(np.ascontiguousarray(features[start:start + per_call], dtype=np.float32))
            with torch.inference_mode():
                out[start:start + batch.shape[0]] = self.network(
                    batch.contiguous(memory_format=torch.channels_last)).numpy()

        map_single_threaded(score, range(0, features.shape[0], per_call))
        return out

    def score_cells(self, terrain: TerrainMap, rows: np.ndarray, cols: np.ndarray) -> np.ndarray:
        """Cost of each cell ``(rows[k], cols[k])`` from its window alone: float32 ``[N]``, NaN
        where the window leaves the map or holds too many unknown cells."""
        self.check_map(terrain)
        rows = np.asarray(rows)
        cols = np.asarray(cols)
        if rows.shape != cols.shape or rows.ndim != 1 or not (np.issubdtype(rows.dtype, np.integer)
                                                             and np.issubdtype(cols.dtype, np.integer)):
            raise ModelError("rows and cols must be 1-D integer arrays of one length")
        cells = terrain.stack(self.channels)
        limit = max_unknown_cells(self.window, self.max_unknown_fraction)
        out = np.full(rows.shape, np.nan, dtype=np.float32)
        on_map = np.flatnonzero(windows_on_map(rows, cols, terrain.shape, self.window))
        for start in range(0, on_map.size, SCORE_BATCH):
            index = on_map[start:start + SCORE_BATCH]
            windows = cell_windows(cells, rows[index], cols[index], self.window)
            accepted = unknown_cells(windows).sum(axis=(1, 2)) <= limit
            features = compute_features(windows[accepted], self.channels, terrain.resolution, self.scales)
            out[index[accepted]] = self.predict(features)
        return out

    @property
    def members(self) -> int:
        """Networks in the model: the ensemble's size (``costmodel.ensemble``), 1 for a single model."""
        return len(self.network.members) if isinstance(self.network, EnsembleNet) else 1

    def costmap(self, terrain: TerrainMap, *, device: str | None = None) -> np.ndarray:
        """Cost of every cell, float32 ``[H, W]``, NaN where it cannot be scored; the whole map
        at once (``device``: a torch device such as ``"cuda"``; default the CPU). An ensemble
        gives its members' mean."""
        return self.costmap_layers(terrain, device=device, sigma=False)["mean"]

    def costmap_layers(self, terrain: TerrainMap, *, device: str | None = None, sigma: bool = True) -> dict:
        """``{"mean": [H, W]}`` as :meth:`costmap`, and with ``sigma`` an ensemble's σ
        (``costmodel.ensemble.sigma``; None for a single model) under ``"sigma"``."""
        self.check_map(terrain)
        height, width = terrain.shape
        w = self.window
        layers = {"mean": np.full((height, width), np.nan, dtype=np.float32)}
        if sigma:
            layers["sigma"] = np.full((height, width), np.nan, dtype=np.float32) if self.members > 1 else None
        if height < w or width < w:
            return layers
        cells = terrain.stack(self.channels)
        features = compute_features(cells, self.channels, terrain.resolution, self.scales)
        nets = list(self.network.members) if self.members > 1 else [self.network]
        torch_device = _torch_device(device)
        costs = np.stack([DenseScorer(net, w, device=torch_device).costs(features) for net in nets])
        found = {"mean": costs.mean(axis=0, dtype=np.float64).astype(np.float32) if len(nets) > 1 else costs[0]}
        if layers.get("sigma") is not None:
            found["sigma"] = ensemble_sigma(costs, self._card["ensemble"]["sigma_floor"])
        unscored = unknown_counts(unknown_cells(cells), w) > max_unknown_cells(w, self.max_unknown_fraction)
        r0, c0 = -window_start(0, w), -window_start(0, w)
        for name, values in found.items():
            values[unscored] = np.nan
            layers[name][r0:r0 + values.shape[0], c0:c0 + values.shape[1]] = values
        return layers

    def save(self, directory: str | os.PathLike) -> Path:
        """Write ``directory/model.safetensors`` and ``directory/card.json``; returns the directory."""
        path, self._card = write_artifact(directory, self.network, self._card)
        return path

    @classmethod
    def from_bytes(cls, weights: bytes, card: dict) -> CostModel:
        """A model from safetensors bytes and a card dict, validated as :func:`load_model` does."""
        return cls(*network_from_bytes(weights, card))


def _torch_device(name: str | None) -> torch.device:
    """``name`` as a torch device that is present here (default the CPU); ModelError otherwise."""
    try:
        device = torch.device(name or "cpu")
    except (RuntimeError, TypeError):
        raise ModelError(f"unknown torch device {name!r} (e.g. cpu, cuda, cuda:1)") from None
    if device.type == "cuda" and not torch.cuda.is_available():
        raise ModelError(f"device {name!r} asked for, but this torch build or machine has no CUDA GPU")
    if device.type not in ("cpu", "cuda"):
        raise ModelError(f"device {name!r} is not supported (cpu or cuda)")
    return device


def load_model(path: str | os.PathLike) -> CostModel:
    """The model in directory ``path`` (``model.safetensors`` + ``card.json``), validated."""
    return CostModel(*read_artifact(path))
