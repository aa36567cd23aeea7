"""What a scored model reads from its card: name, robot, channels, window, resolution, cost
method, the unknown-cell rule, the colour scales, and whether a map fits it.

``CostModel`` (``costmodel.model.cost_model``) reads its card through :class:`CardView`;
``HeadingModel`` (``costmodel.model.heading_model``) and ``ResidualModel``
(``costmodel.model.residual``) through :class:`MapFrameHeadingView`."""

from __future__ import annotations

import copy

import numpy as np

from costmodel.core.errors import ModelError
from costmodel.core.terrain_map import TerrainMap
from costmodel.core.resample import same_grid
from costmodel.model.card_checks import window_geometry
from costmodel.model.derived import missing_layers, model_stack


class CardView:
    """Read-only properties of ``self._card`` (a validated model card)."""

    _card: dict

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

    @property
    def derived(self) -> dict[str, str]:
        """The channels the model computes from the map (``costmodel.model.derived``; card
        ``normalisation.derived``, none in older cards) and their definitions."""
        return dict(self._card["normalisation"].get("derived", {}))

    def input_cells(self, terrain: TerrainMap) -> np.ndarray:
        """float32 ``[C, H, W]``: the map's layers the model reads, its derived ones computed
        over the whole map (``costmodel.model.derived.model_stack``); windows are cut from these."""
        return model_stack(terrain, self.channels, self.derived)

    def check_map(self, terrain: TerrainMap) -> None:
        """Raise ModelError naming what does not fit: missing channels or another resolution."""
        missing = missing_layers(terrain, self.channels, self.derived)
        if missing:
            raise ModelError(f"model {self.name!r} needs map layer(s) {', '.join(missing)}; "
                             f"the map has {', '.join(terrain.channels)}")
        if not same_grid(terrain.resolution, self.resolution):
            raise ModelError(f"map resolution {terrain.resolution:g} m does not fit model {self.name!r}, "
                             f"trained at {self.resolution:g} m per cell (resample the map)")


class MapFrameHeadingView(CardView):
    """A heading-aware model whose windows are cut on the map's grid (``terrex-fourier-v1``,
    ``terrex-residual-v1``): the heading enters after the window (the Fourier head, the linear
    part), so nothing is cut ahead and K comes from the card."""

    @property
    def headings(self) -> int:
        """K, the heading bins of the model's costmaps by default (the card's ``headings``)."""
        return window_geometry(self._card)[2]

    @property
    def window_frame(self) -> str:
        """``"map"``: the window is cut on the map's grid; the heading enters after it."""
        return "map"

    @property
    def window_ahead(self) -> int:
        return 0
