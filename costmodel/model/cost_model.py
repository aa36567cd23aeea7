"""A trained cost model: its network and card, and the two ways of scoring a map with it.

``score_cells`` is the reference semantics: each listed cell's window is cut from the map (a
robot-frame model's: resampled on the grid rotated to the given yaw), its features computed
from those cells alone, and the regressor run on it. ``costmap`` scores every cell of a map at
once (``costmodel.model.dense``), for every heading bin of a robot-frame model, and equals
``score_cells`` on every cell (at each bin's heading) to 1e-4 relative. Both give NaN where
the window leaves the map or holds more than the card's ``max_unknown_fraction`` of unknown
cells (centre convention: ``costmodel.model.samples``; rotated windows: ``costmodel.model.oriented``).

**Heading bins.** A map-frame model has one bin (K = 1: its cost does not depend on the
heading); a robot-frame model has the card's ``headings`` K, bin ``k`` centred on 2πk/K.
``costmap(heading=...)`` selects ``"min"`` (default: per cell the least cost over the bins),
a bin index, or ``"all"`` (``[K, H, W]``), and ``layer="mean"`` (σ is an ensemble's).
"""

from __future__ import annotations

import copy
import os
from collections.abc import Iterator, Sequence
from pathlib import Path

import numpy as np
import torch

from costmodel.model.artifact import network_from_bytes, read_artifact, write_artifact
from costmodel.model.card_checks import validate_card, window_geometry
from costmodel.core.budget import check_output_values
from costmodel.model.card_view import CardView
from costmodel.model.dense import DenseScorer, heading_costmap, map_frame_member_outputs
from costmodel.model.ensemble import EnsembleNet
from costmodel.model.ensemble import sigma as ensemble_sigma
from costmodel.core.errors import ModelError
from costmodel.model.features import compute_features, unknown_cells
from costmodel.model.network import ARCHITECTURE_ID, CostNet
from costmodel.model.oriented import bin_heading, heading_bins, heading_count, heading_windows, no_layer, select_heading
from costmodel.model.samples import cell_windows, max_unknown_cells, windows_on_map
from costmodel.model.torch_threads import map_single_threaded, torch_device
from costmodel.core.terrain_map import TerrainMap


SCORE_BATCH = 4096         # windows cut out and featurised at a time by score_cells
# corner positions per forward call (per worker thread): ~500 windows of 8 cells, ~110 of 16,
# small enough to stay in cache (measured: 4096 windows per call were 2x slower for w = 16)
PREDICT_POSITIONS = 24576


class CostModel(CardView):
    """A network and the card that describes it (see docs/model.md); its card's fields as
    :class:`~costmodel.model.card_view.CardView` reads them."""

    def __init__(self, network: CostNet, card: dict) -> None:
        self.network = network.eval()
        self._card = validate_card(copy.deepcopy(card))
        if self._card["architecture"]["id"] != ARCHITECTURE_ID:
            raise ModelError(f"a CostModel holds a {ARCHITECTURE_ID} card, not {self._card['architecture']['id']!r} "
                             "(costmodel.load_model returns the model of any architecture)")

    @property
    def window_frame(self) -> str:
        """``"map"`` (windows on the map's grid) or ``"robot"`` (rotated to the heading)."""
        return window_geometry(self._card)[0]

    @property
    def window_ahead(self) -> int:
        """Cells a robot-frame window's centre lies ahead of the scored cell (0: centred)."""
        return window_geometry(self._card)[1]

    @property
    def headings(self) -> int:
        """K, the heading bins of the model's costmaps (1 for a map-frame model)."""
        return window_geometry(self._card)[2]

    def predict(self, features: np.ndarray) -> np.ndarray:
        """Costs of windows given as corner features ``[N, C_in, w-1, w-1]`` (float32 ``[N]``),
        batches spread over torch's threads as in ``costmodel.model.torch_threads.map_single_threaded``."""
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

    def score_cells(self, terrain: TerrainMap, rows: np.ndarray, cols: np.ndarray,
                    yaw: np.ndarray | float | None = None) -> np.ndarray:
        """Cost of each cell ``(rows[k], cols[k])`` from its window alone: float32 ``[N]``, NaN
        where the window leaves the map or holds too many unknown cells. ``yaw``: heading in
        radians (counter-clockwise from +x), one per cell or one for all; a robot-frame model
        needs it (its window is rotated to it), a map-frame model ignores it."""
        self.check_map(terrain)
        rows = np.asarray(rows)
        cols = np.asarray(cols)
        if rows.shape != cols.shape or rows.ndim != 1 or not (np.issubdtype(rows.dtype, np.integer)
                                                             and np.issubdtype(cols.dtype, np.integer)):
            raise ModelError("rows and cols must be 1-D integer arrays of one length")
        robot_frame = self.window_frame == "robot"
        if robot_frame:
            if yaw is None:
                raise ModelError(f"model {self.name!r} has robot-frame windows: score_cells needs the yaw")
            yaw = np.broadcast_to(np.asarray(yaw, dtype=np.float64), rows.shape)
            if not np.isfinite(yaw).all():
                raise ModelError("yaw must be finite radians")
        cells = self.input_cells(terrain)
        limit = max_unknown_cells(self.window, self.max_unknown_fraction)
        out = np.full(rows.shape, np.nan, dtype=np.float32)
        candidates = (np.arange(rows.size) if robot_frame
                      else np.flatnonzero(windows_on_map(rows, cols, terrain.shape, self.window)))
        for start in range(0, candidates.size, SCORE_BATCH):
            index = candidates[start:start + SCORE_BATCH]
            if robot_frame:
                windows, outside = heading_windows(cells, terrain, rows[index], cols[index], yaw[index],
                                                   self.window, self.window_ahead)
                on_map = ~outside.any(axis=(1, 2))
            else:
                windows = cell_windows(cells, rows[index], cols[index], self.window)
                on_map = np.ones(index.size, dtype=bool)
            accepted = on_map & (unknown_cells(windows).sum(axis=(1, 2)) <= limit)
            features = compute_features(windows[accepted], self.channels, terrain.resolution, self.scales)
            out[index[accepted]] = self.predict(features)
        return out

    @property
    def members(self) -> int:
        """Networks in the model: the ensemble's size (``costmodel.model.ensemble``), 1 for a single model."""
        return len(self.network.members) if isinstance(self.network, EnsembleNet) else 1

    @property
    def layer_names(self) -> tuple[str, ...]:
        """The layers of the model's costmaps: ``"mean"`` (the cost), and an ensemble's ``"sigma"``."""
        return ("mean", "sigma") if self.members > 1 else ("mean",)

    def costmap(self, terrain: TerrainMap, *, heading: str | int = "min", layer: str = "mean",
                headings: int | None = None, device: str | None = None) -> np.ndarray:
        """Cost of every cell, float32, NaN where it cannot be scored; the whole map at once.

        ``heading``: ``"min"`` (default) — per cell the least cost over the heading bins (bins
        where the cell is NaN skipped), ``[H, W]``; a bin index ``k`` — bin ``k``'s costs
        (heading 2πk/K), ``[H, W]``; ``"all"`` — ``[K, H, W]``. A map-frame model has K = 1
        (``"min"`` and bin 0 are its costmap, ``"all"`` is ``[1, H, W]``). ``layer``:
        ``"mean"`` (an ensemble's: its members' mean) or ``"sigma"`` (an ensemble's σ,
        ``costmodel.model.ensemble.sigma``; with ``"min"``, the σ of each cell's least-cost bin).
        ``headings``: K (default the card's ``headings``; a map-frame model has only 1).
        ``device``: a torch device such as ``"cuda"`` (default the CPU)."""
        return self.costmap_layers(terrain, heading=heading, layers=(layer,), headings=headings, device=device)[layer]

    def costmap_layers(self, terrain: TerrainMap, *, heading: str | int = "min", layers: Sequence[str] | None = None,
                       headings: int | None = None, device: str | None = None) -> dict[str, np.ndarray]:
        """The ``layers`` of :meth:`costmap` (default :attr:`layer_names`: the mean, and an
        ensemble's σ) from one pass of the networks, by name."""
        names = self.layer_names if layers is None else tuple(layers)
        for name in names:
            if name not in self.layer_names:
                raise no_layer(name, self.name)
        with_sigma = "sigma" in names
        selected = self._selected(terrain, heading, headings, device, sigma=with_sigma)
        index = {"mean": 0, "sigma": 1}
        return {name: selected[:, index[name]] if heading == "all" else selected[index[name]] for name in names}

    def _selected(self, terrain: TerrainMap, heading: str | int, headings: int | None, device: str | None,
                  sigma: bool) -> np.ndarray:
        """The heading selection of the per-bin layers ``[L, H, W]`` (mean, and σ when asked)."""
        count = self._heading_count(headings)
        bins = heading_bins(heading, count)
        self.check_map(terrain)
        if heading == "all":
            check_output_values(count * terrain.shape[0] * terrain.shape[1] * (2 if sigma else 1),
                                f"costmap of {count} headings")
        per_bin = self._bin_costmaps(terrain, bins, count, torch_device(device), sigma)
        return select_heading(per_bin, heading, count)              # [L, H, W] or [K, L, H, W]

    def _heading_count(self, headings: int | None) -> int:
        count = heading_count(headings, self.headings)
        if headings is None:
            return count
        if self.window_frame == "map" and count != 1:
            raise ModelError(f"model {self.name!r} has map-frame windows: its costs do not depend on the "
                             "heading, it has one heading bin (headings=1)")
        return count

    def _bin_costmaps(self, terrain: TerrainMap, bins: list[int], count: int, device: torch.device,
                      sigma: bool = False) -> Iterator[np.ndarray]:
        """Layers ``[L, H, W]`` of each heading bin of ``bins`` (of ``count``), one bin at a time
        (a map-frame model: its one costmap): the mean cost, and with ``sigma`` an ensemble's σ.
        An ensemble's members share the map's features (map frame) and the unknown-cell rule."""
        height, width = terrain.shape
        w = self.window
        layers = 2 if sigma else 1
        if height < w or width < w:
            for _ in bins:
                yield np.full((layers, height, width), np.nan, dtype=np.float32)
            return
        cells = self.input_cells(terrain)
        nets = list(self.network.members) if self.members > 1 else [self.network]
        scorers = [DenseScorer(net, w, device=device) for net in nets]
        limit = max_unknown_cells(w, self.max_unknown_fraction)
        if self.window_frame == "robot":
            for k in bins:
                yield self._combine([heading_costmap(scorer, cells, terrain, bin_heading(k, count),
                                                     channels=self.channels, scales=self.scales, max_unknown=limit,
                                                     ahead=self.window_ahead) for scorer in scorers], sigma)
            return
        members = map_frame_member_outputs(scorers, cells, terrain, channels=self.channels, scales=self.scales,
                                           max_unknown=limit, head=self.network.architecture.adjust)
        yield self._combine(list(members[:, 0]), sigma)

    def _combine(self, member_maps: list[np.ndarray], sigma: bool) -> np.ndarray:
        """``[L, H, W]`` from the members' costmaps: their mean (one member: its costmap), and
        with ``sigma`` the ensemble's σ."""
        if len(member_maps) == 1:
            return member_maps[0][None]
        stack = np.stack(member_maps)
        mean = stack.mean(axis=0, dtype=np.float64).astype(np.float32)
        if not sigma:
            return mean[None]
        return np.stack([mean, ensemble_sigma(stack, self._card["ensemble"]["sigma_floor"])])

    def save(self, directory: str | os.PathLike) -> Path:
        """Write ``directory/model.safetensors`` and ``directory/card.json``; returns the directory."""
        path, self._card = write_artifact(directory, self.network, self._card)
        return path

    @classmethod
    def from_bytes(cls, weights: bytes, card: dict) -> CostModel:
        """A model from safetensors bytes and a card dict, validated as :func:`load_model` does."""
        return cls(*network_from_bytes(weights, card))


def load_cost_model(path: str | os.PathLike) -> CostModel:
    """The ``terrex-cnn-v1`` model in directory ``path``, validated; a ModelError for any other
    architecture (what the thesis protocols and transfer read: their models are this network)."""
    return CostModel(*read_artifact(path))
