"""One scoring call for every model and every consumer: :func:`score` turns a map into a
:class:`ScoredCostmap` — the grid decision, resampling, scoring and resampling back in one
place — for the CLI, the service's scorer and store, and the hand-off to ``planner``.

A model is anything with the :class:`ScoringModel` interface: a trained
:class:`~costmodel.model.cost_model.CostModel` (``costmodel.load_model``; an ensemble gives
``sigma`` beside ``mean``) or the built-in ``builtin:geometric``
(:class:`~costmodel.model.geometric.GeometricModel`). A model family gives its costmaps as
named layers over K heading bins from one pass (``costmap_layers``); :func:`score` and
:class:`ScoredCostmap` carry whatever layers and K it gives, so a new family (a heading-aware
architecture with K bins from one pass, a ``p_stuck`` layer beside ``mean``) needs no new
plumbing here (docs/architecture.md, "How a new architecture plugs in").

**The grid decision.** A map on the model's grid (``costmodel.core.resample.same_grid``) is
scored as it is; any other is resampled to the model's resolution (``resample``: anchored at
the map's origin, in its frame), scored there, and — with ``resample_back`` — each layer moved
back onto the map's grid (nearest cell when the map is finer, the mean when coarser).

**Headings.** ``heading="min"`` (default): per cell the least-cost bin, ``[H, W]`` (σ and any
other layer: that bin's); a bin index ``k``: bin k (heading 2πk/K from +x), ``[H, W]``;
``"all"``: every bin, ``[K, H, W]`` (K = 1 for a heading-free model), and beside them the
``"min"`` selection (:attr:`ScoredCostmap.least`, chosen on the model's grid before any
resampling back, as ``heading="min"`` would give it).
"""

from __future__ import annotations

import os
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from typing import Protocol, Union

import numpy as np

from costmodel.core.errors import TerrexError
from costmodel.core.resample import resample, resample_array, same_grid
from costmodel.core.terrain_map import TerrainMap
from planner.geometry import GridGeometry

Heading = Union[str, int]   # "min", "all", or a heading bin index
MEAN, SIGMA = "mean", "sigma"


class ScoringModel(Protocol):
    """What :func:`score` needs of a model (``CostModel`` and ``GeometricModel`` have it)."""

    @property
    def name(self) -> str: ...

    @property
    def robot(self) -> str: ...

    @property
    def resolution(self) -> float: ...

    @property
    def headings(self) -> int | None: ...

    @property
    def layer_names(self) -> tuple[str, ...]: ...

    def costmap_layers(self, terrain: TerrainMap, *, heading: Heading = "min", layers: Sequence[str] | None = None,
                       device: str | None = None) -> dict[str, np.ndarray]: ...


@dataclass(frozen=True)
class ScoredCostmap:
    """A map scored by a model, on the grid its layers lie on.

    ``layers``: float32 arrays by name — ``"mean"`` (the cost) and what else the model gives
    (an ensemble's ``"sigma"``) — ``[H, W]``, or ``[K, H, W]`` for ``heading="all"``, NaN where
    a cell cannot be scored. ``least``: the ``heading="min"`` selection of the same layers
    ``[H, W]`` (for ``"min"`` the layers themselves, for ``"all"`` chosen from the bins; None for
    one bin). ``grid``: the cells the layers cover (``planner.geometry``; with ``shape`` what a
    planner takes); ``terrain``: the map on that grid (the map itself, or the map resampled to
    the model's resolution), whose layers outputs put beside the costs. ``resampled_from``: the
    map's resolution (m) when it was resampled to the model's, else None; ``on_map_grid``: the
    layers lie on the map's own grid (not resampled, or moved back). ``headings`` K; ``model``
    and ``robot`` name what scored it."""

    grid: GridGeometry
    shape: tuple[int, int]
    terrain: TerrainMap
    headings: int
    heading: Heading
    layers: Mapping[str, np.ndarray]
    least: Mapping[str, np.ndarray] | None
    resampled_from: float | None
    on_map_grid: bool
    model: str
    robot: str

    @property
    def mean(self) -> np.ndarray:
        """The cost at the heading selection."""
        return self.layers[MEAN]

    @property
    def sigma(self) -> np.ndarray | None:
        """An ensemble's σ at the heading selection (None for a model without uncertainty)."""
        return self.layers.get(SIGMA)

    @property
    def resampled(self) -> bool:
        """The map was scored at the model's resolution, not its own."""
        return self.resampled_from is not None


def score(model: ScoringModel, terrain: TerrainMap, *, heading: Heading = "min", layers: Sequence[str] | None = None,
          resample_back: bool = False, device: str | None = None) -> ScoredCostmap:
    """``terrain`` scored by ``model`` whatever the map's resolution (module docstring): the
    ``layers`` asked (default every layer the model gives, ``model.layer_names``) at the
    ``heading`` selection, from one pass of the model. ``device``: a torch device for trained
    models (default the CPU). A layer the model does not have, a heading bin it does not have
    or a map without the model's channels is a clear error (the model's own)."""
    same = same_grid(terrain.resolution, model.resolution)
    scored = terrain if same else resample(terrain, model.resolution)
    count = model.headings or 1
    values = model.costmap_layers(scored, heading=heading, layers=layers, device=device)
    values = {name: _float32(array[None] if heading == "all" and array.ndim == 2 else array)
              for name, array in values.items()}
    least = values if heading == "min" else _least(values, count) if heading == "all" else None
    grid_map = scored
    if resample_back and not same:
        def back(found: Mapping[str, np.ndarray]) -> dict[str, np.ndarray]:
            return {name: resample_array(array, scored.resolution, terrain.resolution, terrain.shape, how="mean")
                    for name, array in found.items()}

        values = back(values)
        least = values if heading == "min" else None if least is None else back(least)
        grid_map = terrain
    return ScoredCostmap(grid=grid_map.geometry, shape=grid_map.shape, terrain=grid_map, headings=count,
                         heading=heading, layers=values, least=least,
                         resampled_from=None if same else terrain.resolution, on_map_grid=same or resample_back,
                         model=model.name, robot=model.robot)


def _least(bins: Mapping[str, np.ndarray], count: int) -> dict[str, np.ndarray]:
    """The ``"min"`` selection of ``[K, H, W]`` layers: per cell every layer of the bin with the
    least mean (``costmodel.model.oriented.select_heading``, the rule the models use)."""
    from costmodel.model.oriented import select_heading

    names = [MEAN, *(name for name in bins if name != MEAN)]
    chosen = select_heading((np.stack([bins[name][k] for name in names]) for k in range(count)), "min", count)
    return {name: _float32(chosen[i]) for i, name in enumerate(names)}


def _float32(values: np.ndarray) -> np.ndarray:
    return np.ascontiguousarray(values, dtype=np.float32)


def planning_heading(model: ScoringModel) -> Heading:
    """The heading selection plans take of ``model``: every bin (``"all"``) of a model with
    heading bins (a map-frame trained model: its one, ``[1, H, W]``), else ``"min"``."""
    return "all" if model.headings else "min"


def planning_costmap(model: ScoringModel, terrain: TerrainMap, *, device: str | None = None) -> ScoredCostmap:
    """The costmap of ``terrain`` to plan on (``planner.plan``'s ``costmap`` and ``sigma``:
    :attr:`ScoredCostmap.mean` and :attr:`ScoredCostmap.sigma`, on :attr:`ScoredCostmap.grid`):
    :func:`score` at :func:`planning_heading`, every layer of the model from one pass."""
    return score(model, terrain, heading=planning_heading(model), device=device)


def resolve_model(reference: str | os.PathLike, robot: str | None = None) -> ScoringModel:
    """A model from a reference: ``builtin:geometric`` (needs ``robot``) or a model directory.
    With ``robot`` given, a trained model must be that robot's."""
    from costmodel.model.geometric import builtin_model, is_builtin

    text = os.fspath(reference)
    if is_builtin(text):
        if robot is None:
            raise TerrexError(f"{text} is built for a robot: name it (--robot scarab2, spot or pioneer3at)")
        return builtin_model(text, robot)
    from costmodel.model.loading import load_model

    model = load_model(text)
    if robot is not None and model.robot != robot:
        raise TerrexError(f"model {model.name!r} is for {model.robot!r}, not {robot!r}")
    return model
