"""A heading-aware cost model (``terrex-fourier-v1``, ``costmodel.model.fourier``): its network and
card, and the two ways of scoring a map with it.

``score_cells`` is the reference: each listed cell's map-frame window is cut from the map, its
corner features computed from those cells alone, the network gives the window's Fourier
coefficients of the log-cost in the heading, and they are evaluated at the given yaw —
continuous, one per cell. ``costmap`` scores every cell at once (``costmodel.model.dense``:
the trunk runs once over the map) and evaluates the coefficients at the K heading bins
``2πk/K`` inside each tile; it equals ``score_cells`` at each bin's heading to 1e-4 relative.
Both give NaN where the window leaves the map or holds more than the card's
``max_unknown_fraction`` of unknown cells — a rule of the cell, not of the heading: a cell is
scored in every bin or in none.

It is a ``costmodel.model.costmaps.ScoringModel``: ``score()``, the CLI, the service and
oriented planning take it as they take a ``CostModel`` (``costmodel.load_model`` returns one
for a ``terrex-fourier-v1`` card); its layer is ``"mean"``, and an ensemble's
(``costmodel.model.ensemble``: members of this architecture) also ``"sigma"``, per heading bin.

Selections as for ``CostModel.costmap``: ``heading="min"`` (per cell the least cost over the K
bins, ``[H, W]``; computed as the cost of the least log-cost, which is the same because the
output adjustment is monotone, without holding K maps), a bin index ``k`` (that bin only), or
``"all"`` (``[K, H, W]``, checked against the output budget first).
"""

from __future__ import annotations

import copy
import os
from collections.abc import Callable, Sequence
from pathlib import Path

import numpy as np
import torch
import torch.nn.functional as F

from costmodel.core.errors import ModelError
from costmodel.core.terrain_map import TerrainMap
from costmodel.model.card_view import MapFrameHeadingView
from costmodel.model.artifact import load_network, read_network, write_artifact
from costmodel.model.card_checks import validate_card
from costmodel.model.dense import DenseScorer, map_frame_outputs
from costmodel.model.ensemble import EnsembleNet, sigma_of_spread
from costmodel.model.features import compute_features, unknown_cells
from costmodel.model.fourier import FOURIER_ID, FourierNet, heading_basis
from costmodel.model.oriented import bin_heading, costmap_request
from costmodel.model.samples import cell_windows, max_unknown_cells, windows_on_map
from costmodel.model.torch_threads import map_single_threaded, torch_device

SCORE_BATCH = 4096               # windows cut out and featurised at a time by score_cells
PREDICT_POSITIONS = 24576        # corner positions per forward call (per worker thread)


class HeadingModel(MapFrameHeadingView):
    """A ``terrex-fourier-v1`` network (or an ensemble of them) and the card that describes it
    (docs/model.md); its card's fields as :class:`~costmodel.model.card_view.MapFrameHeadingView` reads them."""

    def __init__(self, network: FourierNet | EnsembleNet, card: dict) -> None:
        card = validate_card(copy.deepcopy(card))
        nets = list(network.members) if isinstance(network, EnsembleNet) else [network]
        if card["architecture"]["id"] != FOURIER_ID or not all(isinstance(net, FourierNet) for net in nets):
            raise ModelError(f"a HeadingModel holds a {FOURIER_ID} network (or an ensemble of them) and card")
        if (len(nets) > 1) != ("ensemble" in card):
            raise ModelError("an ensemble's card has an ensemble block, a single network's none")
        self.network = network.eval()
        self._nets: list[FourierNet] = nets
        self._card = card

    @property
    def members(self) -> int:
        """Networks in the model: the ensemble's size, 1 for a single network."""
        return len(self._nets)

    @property
    def member_networks(self) -> list[FourierNet]:
        """The model's networks (one for a single model)."""
        return list(self._nets)

    @property
    def layer_names(self) -> tuple[str, ...]:
        """The layers of the model's costmaps: ``"mean"`` (the cost; an ensemble's: its members'
        mean) and an ensemble's ``"sigma"``."""
        return ("mean", "sigma") if self.members > 1 else ("mean",)

    @property
    def harmonics(self) -> int:
        """M, the highest harmonic of the heading in the log-cost."""
        return self.network.architecture.harmonics

    # --- single windows: the reference ----------------------------------------------------

    def predict(self, features: np.ndarray, yaw: np.ndarray | float) -> np.ndarray:
        """Costs (float32 ``[N]``) of windows given as corner features ``[N, C_in, w-1, w-1]``
        at headings ``yaw`` (radians, one per window or one for all), batches spread over
        torch's threads."""
        yaw = np.broadcast_to(np.asarray(yaw, dtype=np.float64), (features.shape[0],))
        basis = torch.from_numpy(heading_basis(yaw, self.harmonics).astype(np.float32))
        out = np.empty(features.shape[0], dtype=np.float32)
        per_call = max(1, PREDICT_POSITIONS // (features.shape[-1] * features.shape[-2]))

        def score(start: int) -> None:
            batch = torch.from_numpy(np.ascontiguousarray(features[start:start + per_call], dtype=np.float32))
            with torch.inference_mode():
                out[start:start + batch.shape[0]] = self.network(
                    batch.contiguous(memory_format=torch.channels_last), basis[start:start + batch.shape[0]]).numpy()

        map_single_threaded(score, range(0, features.shape[0], per_call))
        return out

    def score_cells(self, terrain: TerrainMap, rows: np.ndarray, cols: np.ndarray,
                    yaw: np.ndarray | float | None = None) -> np.ndarray:
        """Cost of each cell ``(rows[k], cols[k])`` heading ``yaw`` (radians counter-clockwise
        from +x, one per cell or one for all; continuous; required) from its window alone:
        float32 ``[N]``, NaN where the window leaves the map or holds too many unknown cells."""
        self.check_map(terrain)
        if yaw is None:
            raise ModelError(f"model {self.name!r} is heading-aware: score_cells needs the yaw")
        rows, cols = np.asarray(rows), np.asarray(cols)
        if rows.shape != cols.shape or rows.ndim != 1 or not (np.issubdtype(rows.dtype, np.integer)
                                                             and np.issubdtype(cols.dtype, np.integer)):
            raise ModelError("rows and cols must be 1-D integer arrays of one length")
        try:
            yaw = np.broadcast_to(np.asarray(yaw, dtype=np.float64), rows.shape)
        except ValueError:
            raise ModelError(f"yaw must be one heading or one per cell ({rows.size}), got shape "
                             f"{np.shape(yaw)}") from None
        if not np.isfinite(yaw).all():
            raise ModelError("yaw must be finite radians")
        cells = self.input_cells(terrain)
        limit = max_unknown_cells(self.window, self.max_unknown_fraction)
        out = np.full(rows.shape, np.nan, dtype=np.float32)
        candidates = np.flatnonzero(windows_on_map(rows, cols, terrain.shape, self.window))
        for start in range(0, candidates.size, SCORE_BATCH):
            index = candidates[start:start + SCORE_BATCH]
            windows = cell_windows(cells, rows[index], cols[index], self.window)
            accepted = unknown_cells(windows).sum(axis=(1, 2)) <= limit
            features = compute_features(windows[accepted], self.channels, terrain.resolution, self.scales)
            out[index[accepted]] = self.predict(features, yaw[index[accepted]])
        return out

    # --- whole maps ---------------------------------------------------------------------------

    def coefficient_map(self, terrain: TerrainMap, *, device: str | None = None) -> np.ndarray:
        """float32 ``[2M + 1, H, W]``: every cell's coefficients ``a0, a1, b1, …`` of its
        unadjusted log-cost z(θ) (``costmodel.model.fourier``), NaN where not scored — a pose
        at any yaw θ costs ``adjust(heading_basis(θ) · coefficients)``. A single network's only:
        an ensemble's mean cost is no one Fourier series."""
        self.check_map(terrain)
        if self.members > 1:
            raise ModelError(f"model {self.name!r} is an ensemble of {self.members}: its mean cost has no "
                             "coefficient map (score it with costmap)")
        return self._outputs(self._nets[0], terrain, None, device)

    def costmap_layers(self, terrain: TerrainMap, *, heading: str | int = "min", layers: Sequence[str] | None = None,
                       headings: int | None = None, device: str | None = None) -> dict[str, np.ndarray]:
        """The ``layers`` of :meth:`costmap` by name (``"mean"``, an ensemble's ``"sigma"``) from
        one pass of the networks, as ``score()`` asks them."""
        names, count, bins = costmap_request(self, terrain, heading, layers, headings)
        basis = heading_basis(np.array([bin_heading(k, count) for k in bins]), self.harmonics)
        adjust = self.network.architecture.adjust
        if self.members == 1:
            values = self._outputs(self._nets[0], terrain, _bins_head(basis, adjust, least=heading == "min"), device)
            return {"mean": values if heading == "all" else values[0]}
        mean, spread = self._member_moments(terrain, _bins_head(basis, adjust, least=False), device)
        selected = {"mean": mean, "sigma": sigma_of_spread(spread, self._card["ensemble"]["sigma_floor"])}
        if heading == "min":
            # σ of each cell's least-cost bin (as CostModel's), a cell scored in every bin or none
            scored = np.isfinite(mean[0])
            least = np.where(scored, np.argmin(np.where(np.isfinite(mean), mean, np.inf), axis=0), 0)[None]
            selected = {name: np.take_along_axis(layer, least, axis=0) for name, layer in selected.items()}
        return {name: selected[name] if heading == "all" else selected[name][0] for name in names}

    def costmap(self, terrain: TerrainMap, *, heading: str | int = "min", layer: str = "mean",
                headings: int | None = None, device: str | None = None) -> np.ndarray:
        """Cost of every cell, float32, NaN where it cannot be scored, for K heading bins
        (``headings``, default the card's; bin ``k`` at heading ``2πk/K``): ``heading="min"``
        (default) per cell the least cost over the bins, ``[H, W]``; a bin index ``k``, that
        bin's ``[H, W]``; ``"all"``, ``[K, H, W]``. ``device``: a torch device such as
        ``"cuda"`` (default the CPU). ``layer``: ``"mean"`` or an ensemble's ``"sigma"``
        (``costmodel.model.ensemble.sigma`` per bin; with ``"min"``, the σ of each cell's
        least-cost bin)."""
        return self.costmap_layers(terrain, heading=heading, layers=(layer,), headings=headings,
                                   device=device)[layer]

    def _member_moments(self, terrain: TerrainMap, head: Callable[[torch.Tensor], torch.Tensor],
                        device: str | None) -> tuple[np.ndarray, np.ndarray]:
        """The members' mean cost ``[K, H, W]`` (float32) per bin of ``head`` and their sample
        variance (float64, ``ddof = 1``), one member's costmap held at a time."""
        total = squares = None
        for net in self._nets:
            values = self._outputs(net, terrain, head, device).astype(np.float64)
            total = values if total is None else total + values
            squares = values * values if squares is None else squares + values * values
        assert total is not None and squares is not None
        count = len(self._nets)
        spread = np.maximum(squares - total * total / count, 0.0) / (count - 1)
        return (total / count).astype(np.float32), spread

    def _outputs(self, network: FourierNet, terrain: TerrainMap, head: Callable[[torch.Tensor], torch.Tensor] | None,
                 device: str | None) -> np.ndarray:
        scorer = DenseScorer(network, self.window, device=torch_device(device))
        limit = max_unknown_cells(self.window, self.max_unknown_fraction)
        return map_frame_outputs(scorer, self.input_cells(terrain), terrain, channels=self.channels,
                                 scales=self.scales, max_unknown=limit, head=head)

    # --- artifact -----------------------------------------------------------------------------

    def save(self, directory: str | os.PathLike) -> Path:
        """Write ``directory/model.safetensors`` and ``directory/card.json``; returns the directory."""
        path, self._card = write_artifact(directory, self.network, self._card)
        return path

    @classmethod
    def from_bytes(cls, weights: bytes, card: dict) -> HeadingModel:
        """A model from safetensors bytes and a card dict, validated as :func:`load_heading_model` does."""
        network, card = load_network(weights, card, (FOURIER_ID,))
        return cls(network, card)


def load_heading_model(path: str | os.PathLike) -> HeadingModel:
    """The ``terrex-fourier-v1`` model in directory ``path`` (``model.safetensors`` + ``card.json``),
    validated (``costmodel.model.artifact``: bounds first, nothing built before they hold)."""
    network, card = read_network(path, (FOURIER_ID,))
    return HeadingModel(network, card)


def _bins_head(basis: np.ndarray, adjust: Callable[[torch.Tensor], torch.Tensor],
               least: bool) -> Callable[[torch.Tensor], torch.Tensor]:
    """A :meth:`DenseScorer.outputs` head: coefficient maps ``[B, 2M+1, h, w]`` → the costs at
    the headings whose :func:`heading_basis` rows are ``basis`` ``[K, 2M+1]``, ``[B, K, h, w]``,
    or with ``least`` their least ``[B, 1, h, w]`` (the least log-cost, adjusted once)."""
    weight = torch.from_numpy(basis.astype(np.float32))[:, :, None, None]

    def head(coefficients: torch.Tensor) -> torch.Tensor:
        z = F.conv2d(coefficients, weight.to(coefficients.device))
        return adjust(z.amin(dim=1, keepdim=True) if least else z)

    return head
