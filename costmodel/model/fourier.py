"""The heading-aware regressor ``terrex-fourier-v1``: a map-frame trunk whose head gives, per
window, a Fourier series of the log-cost in the robot's heading.

The window is cut on the map's own grid (``costmodel.model.samples``: no resampling, so the
whole-map form of ``costmodel.model.dense`` carries over exactly); its corner features pass
through the layers of ``terrex-cnn-v1`` (``costmodel.model.network``: conv1 … drop2), then

* layer 9, **sector pooling** (:class:`SectorPool`): the conv2 positions are averaged over a
  ``g × g`` grid of overlapping square sectors instead of over the whole window, so the head
  knows *where* in the window a feature lies — what is ahead of the robot for one heading is
  behind it for the opposite one (``g = 1`` is global average pooling);
* layers 10-12 as in ``terrex-cnn-v1`` (dense1 on the ``conv2 · g²`` sector averages);
* layer 13, dense2 → ``2M + 1`` **coefficients** ``a0, a1, b1, …, aM, bM`` of the unadjusted
  log-cost as a function of the heading θ (radians, counter-clockwise from +x):

      z(θ) = a0 + Σ_{m=1..M} (a_m cos mθ + b_m sin mθ)

  and the cost at heading θ is ``c_max · tanh(exp(z(θ)) / c_max)`` (Eq. 9, as in
  ``terrex-cnn-v1``).

So one pass of the network per cell gives every heading: a costmap of K heading bins costs
the trunk once and ``K · (2M + 1)`` multiply-adds per cell, and a single pose at a continuous
yaw is the same formula (:func:`heading_basis`). The map-frame window sees every direction,
so a window wider than the footprint (the footprint plus a look-ahead margin on every side)
shows the head what lies ahead at any heading.

The window's symmetries act on the heading exactly (``costmodel.learn.augment``): a
transposition maps θ to π/2 − θ, a flip of x to π − θ, a flip of y to −θ — the heading's
direction ``(cos θ, sin θ)`` transforms like the slope ``(dx, dy)``.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
import torch
from torch import nn

from costmodel.core.errors import ModelError
from costmodel.model.network import MIN_WINDOW, Architecture, TrunkNet

FOURIER_ID = "terrex-fourier-v1"
MAX_HARMONICS = 16
MAX_SECTORS = 4
FOURIER_OUTPUT = "c_max*tanh(exp(z(yaw))/c_max), z(yaw) = a0 + sum_m a_m cos(m yaw) + b_m sin(m yaw)"


@dataclass(frozen=True)
class FourierArchitecture(Architecture):
    """The widths of ``terrex-cnn-v1`` plus ``harmonics`` M (0 … :data:`MAX_HARMONICS`: the
    head's 2M + 1 coefficients; M = 0 does not depend on the heading) and ``sectors`` g
    (1 … :data:`MAX_SECTORS`: layer 9 averages a g × g grid of sectors)."""

    harmonics: int = 4
    sectors: int = 2

    def __post_init__(self) -> None:
        super().__post_init__()
        for name, high in (("harmonics", MAX_HARMONICS), ("sectors", MAX_SECTORS)):
            value = getattr(self, name)
            low = 0 if name == "harmonics" else 1
            if isinstance(value, bool) or not isinstance(value, int) or not low <= value <= high:
                raise ModelError(f"architecture {name} must be an integer in {low}..{high}, got {value!r}")

    @property
    def coefficients(self) -> int:
        """2M + 1, the head's outputs per window."""
        return 2 * self.harmonics + 1

    def min_window(self) -> int:
        """The narrowest window whose conv2 output holds ``sectors`` positions per side."""
        return max(MIN_WINDOW, self.sectors + 5)


def sector_layout(size: int, sectors: int) -> tuple[int, int]:
    """``(side, step)`` of ``sectors`` overlapping square sectors per axis of ``size``
    positions: sector ``i`` covers positions ``i·step … i·step + side − 1``, with
    ``step = ⌊size / sectors⌋`` and ``side = size − (sectors − 1)·step`` (≥ step), so the first
    starts at 0 and the last ends at ``size``. Evenly spaced, so the whole-map form is a box
    average followed by a convolution dilated by ``step`` (``costmodel.model.dense``). One
    sector is the whole extent."""
    if not 1 <= sectors <= size:
        raise ModelError(f"{sectors} sectors do not fit {size} positions")
    step = size // sectors
    return size - (sectors - 1) * step, step


class SectorPool(nn.Module):
    """``[N, C, h, w] → [N, C · g²]``: the mean of each channel over each sector of
    :func:`sector_layout` (order: channel, sector row, sector column — as ``[N, C, g, g]``
    flattened). With g = 1 it is global average pooling. Size-free, like it."""

    def __init__(self, sectors: int) -> None:
        super().__init__()
        self.sectors = sectors

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        if self.sectors == 1:
            return x.mean(dim=(2, 3))
        (rows, row_step), (cols, col_step) = (sector_layout(x.shape[axis], self.sectors) for axis in (2, 3))
        means = [x[:, :, i * row_step:i * row_step + rows, j * col_step:j * col_step + cols].mean(dim=(2, 3))
                 for i in range(self.sectors) for j in range(self.sectors)]
        return torch.stack(means, dim=2).flatten(1)


def heading_basis(yaw: np.ndarray | float, harmonics: int) -> np.ndarray:
    """float64 ``[..., 2M + 1]``: ``1, cos θ, sin θ, …, cos Mθ, sin Mθ`` at headings ``yaw``
    (radians): z(θ) is this row times the coefficients. One rule for every path (costmaps,
    single poses, training), so the same heading gives the same bits."""
    yaw = np.asarray(yaw, dtype=np.float64)
    columns = [np.ones_like(yaw)]
    for m in range(1, harmonics + 1):
        columns += [np.cos(m * yaw), np.sin(m * yaw)]
    return np.stack(columns, axis=-1)


@dataclass(frozen=True)
class HeadingDesign:
    """A robot's heading-aware model: its map-frame window is the robot's footprint window
    (``RobotProfile.window_m``) widened by ``margin_m`` on every side, so that what lies ahead
    at any heading is in it; ``harmonics`` and ``sectors`` as :class:`FourierArchitecture`."""

    margin_m: float
    harmonics: int
    sectors: int


# Chosen by leave-terrain-out cross-validation on design pools of simulated terrain that no
# protocol or bench uses (docs/model.md, "The heading-aware model"); other robots get DEFAULT_DESIGN.
HEADING_DESIGNS = {
    "scarab2": HeadingDesign(margin_m=0.15, harmonics=4, sectors=2),
    "spot": HeadingDesign(margin_m=0.15, harmonics=4, sectors=2),
}
DEFAULT_DESIGN = HeadingDesign(margin_m=0.15, harmonics=4, sectors=2)


def heading_design(profile) -> tuple[int, FourierArchitecture]:
    """``(window in cells, architecture)`` of the heading-aware model of ``profile`` (a
    ``costmodel.core.robots.RobotProfile``): its design of :data:`HEADING_DESIGNS`."""
    design = HEADING_DESIGNS.get(profile.name, DEFAULT_DESIGN)
    architecture = FourierArchitecture(harmonics=design.harmonics, sectors=design.sectors)
    window = profile.window + 2 * round(design.margin_m / profile.resolution)
    return max(window, architecture.min_window()), architecture


class FourierNet(TrunkNet):
    """The heading-aware regressor for feature channels ``features`` (module docstring);
    ``adapter_from`` as in :class:`~costmodel.model.network.CostNet`."""

    architecture: FourierArchitecture

    def __init__(self, features: Sequence[str], architecture: FourierArchitecture = FourierArchitecture(),
                 adapter_from: Sequence[str] | None = None) -> None:
        if not isinstance(architecture, FourierArchitecture):
            raise ModelError("a Fourier network needs a FourierArchitecture")
        super().__init__(features, architecture, adapter_from, pool=SectorPool(architecture.sectors),
                         pooled=architecture.conv2 * architecture.sectors ** 2, outputs=architecture.coefficients)

    def coefficients(self, x: torch.Tensor) -> torch.Tensor:
        """``[N, C_in, w-1, w-1]`` window features → ``[N, 2M + 1]`` coefficients of z(θ)."""
        return self.outputs(x)

    def raw_log_cost(self, x: torch.Tensor, basis: torch.Tensor) -> torch.Tensor:
        """Unadjusted log-costs ``[N]`` of windows ``x`` at the headings whose
        :func:`heading_basis` rows are ``basis`` ``[N, 2M + 1]``."""
        return (self.coefficients(x) * basis.to(x.dtype)).sum(dim=1)

    def forward(self, x: torch.Tensor, basis: torch.Tensor) -> torch.Tensor:
        """Costs ``[N]`` in ``(0, c_max)`` of windows ``x`` at headings given by ``basis``."""
        return self.architecture.adjust(self.raw_log_cost(x, basis))
