"""The heading-aware regressor ``terrex-fourier-v1``: a map-frame trunk whose head gives, per
cell, a Fourier series of the log-cost in the robot's heading, with a look-ahead readout.

The window is cut on the map's own grid (``costmodel.model.samples``: no resampling, so the
whole-map form of ``costmodel.model.dense`` carries over exactly). Its width is the robot's
footprint window ``w`` plus the look-ahead **reach** ``G`` cells on every side. Inside it:

* layers 1-8 of ``terrex-cnn-v1`` (``costmodel.model.network``: conv1 … drop2), unpadded;
* layer 9 ``gap``, a box average over the ``(w − 5)²`` conv2 positions of each footprint
  window (:class:`BoxAverage`): the trunk of ``terrex-cnn-v1`` run at every one of the
  ``(2G + 1)²`` footprint windows within ``G`` cells of the cell;
* layers 10-12 as in ``terrex-cnn-v1``, at each of those positions;
* layer 13, dense2 → ``2M + 1 + G`` channels per position: the centre's ``2M + 1`` own
  coefficients ``a0, a1, b1, …, aM, bM`` and ``G`` **readout** maps ``h_1 … h_G``.

The coefficients of the cell are the centre's own plus, for each ``g``, the degree-M Fourier
projection of ``h_g`` around the circle of radius ``g`` cells (bilinear on the positions'
grid, :func:`readout_kernels`: a fixed linear stencil), so that

    z(θ) = a0 + Σ_{m=1..M} (a_m cos mθ + b_m sin mθ)
         ≈ own(θ) + Σ_g h_g(cell + g·(cos θ, sin θ))

— what lies ``g`` cells ahead along the heading θ (radians, counter-clockwise from +x) reads
into the cost at θ, as in a robot-frame window, while every heading comes from one pass of
the trunk. The cost at θ is ``c_max · tanh(exp(z(θ)) / c_max)`` (Eq. 9, as in
``terrex-cnn-v1``). A costmap of K heading bins costs the trunk once, a fixed ``J × G ×
(2G + 1)²`` readout stencil and ``K · (2M + 1)`` multiply-adds per cell; a single pose at a
continuous yaw is the same formula (:func:`heading_basis`).

**The relief readout** (optional, ``FourierArchitecture.relief_readout``: scales ``r_1 … r_S``
metres; off by default and absent from the card then, so older cards load and score as before).
The derived layer ``elevation.relief`` (``costmodel.model.derived``: the simulator's relief on
the observed map) is read **at each footprint window's centre** — the readout circles' points and
the cell itself — straight from the input features, through the fixed saturating transforms
``1 / (1 + (R / r_j)²)`` (:func:`relief_terms`), and enters as ``S`` extra inputs of layer 13
(dense2, beside dense1's; ``relief_into="dense2"``) or of layer 10 (dense1, beside the pooled
trunk's; ``"dense1"``: then dense1, PReLU and dense2 are a small per-position network over the
trunk's features and the relief, which can weigh the relief by what the trunk sees, e.g. the
colour of grass). So ``h_g(p)`` is a function of the relief at ``p``, and the readout stencil
reads it ``g`` cells ahead along θ: the relief the leading legs meet reaches z(θ) without being
blurred through a whole footprint window's trunk. dense2 stays the one last linear layer (what the
fall-back, the classifier's calibration and transfer scale), and the terms are a per-position
function of the corner features, so the dense costmap, the crops and single windows compute them
alike. The model must read ``elevation.relief``; with ``relief_trunk=False`` only the readout reads
it (conv1 sees it as 0).

The window's symmetries act on the heading exactly (``costmodel.learn.augment``): a
transposition maps θ to π/2 − θ, a flip of x to π − θ, a flip of y to −θ — the heading's
direction ``(cos θ, sin θ)`` transforms like the slope ``(dx, dy)``.
"""

from __future__ import annotations

from collections.abc import Sequence
import math
from dataclasses import asdict, dataclass

import numpy as np
import torch
import torch.nn.functional as F
from torch import nn

from costmodel.core.errors import ModelError
from costmodel.model.derived import RELIEF
from costmodel.model.features import DEFAULT_SCALES
from costmodel.model.network import MIN_WINDOW, Architecture, TrunkNet

FOURIER_ID = "terrex-fourier-v1"
MAX_HARMONICS = 16
MAX_REACH = 8
READOUT_SAMPLES = 64            # points on each readout circle the projection integrates over
MAX_RELIEF_SCALES = 8           # the relief readout's saturating transforms, at most
MAX_RELIEF_SCALE_M = 1.0
RELIEF_INTO = ("dense2", "dense1")   # the layer the relief readout's terms are inputs of
AXIS_EPSILON = 1e-12            # as costmodel.model.oriented: quarter turns sample grid points exactly
FOURIER_OUTPUT = ("c_max*tanh(exp(z(yaw))/c_max), z(yaw) = a0 + sum_m a_m cos(m yaw) + b_m sin(m yaw), "
                  "coefficients = own + readout circles of radius 1..reach")


@dataclass(frozen=True)
class FourierArchitecture(Architecture):
    """The widths of ``terrex-cnn-v1`` plus ``harmonics`` M (0 … :data:`MAX_HARMONICS`: the
    2M + 1 coefficients of z(θ); M = 0 does not depend on the heading) and ``reach`` G
    (0 … :data:`MAX_REACH` cells: the readout circles of radius 1 … G), and ``relief_readout``,
    the scales (metres, each in (0, :data:`MAX_RELIEF_SCALE_M`], at most :data:`MAX_RELIEF_SCALES`)
    of the relief readout's transforms (module docstring; empty: none, the card without the field),
    ``relief_into``, the layer whose inputs they join (:data:`RELIEF_INTO`), and ``relief_trunk``,
    whether the trunk (conv1) reads the relief layer too (False: the readout alone reads it)."""

    harmonics: int = 4
    reach: int = 3
    relief_readout: tuple[float, ...] = ()
    relief_into: str = "dense2"
    relief_trunk: bool = True

    def __post_init__(self) -> None:
        super().__post_init__()
        for name, high in (("harmonics", MAX_HARMONICS), ("reach", MAX_REACH)):
            value = getattr(self, name)
            if isinstance(value, bool) or not isinstance(value, int) or not 0 <= value <= high:
                raise ModelError(f"architecture {name} must be an integer in 0..{high}, got {value!r}")
        scales = self.relief_readout
        if (not isinstance(scales, (list, tuple)) or len(scales) > MAX_RELIEF_SCALES
                or not all(isinstance(r, (int, float)) and not isinstance(r, bool) and math.isfinite(r)
                           and 0 < r <= MAX_RELIEF_SCALE_M for r in scales)):
            raise ModelError(f"architecture relief_readout must be a list of at most {MAX_RELIEF_SCALES} scales "
                             f"in (0, {MAX_RELIEF_SCALE_M:g}] metres, got {scales!r}")
        object.__setattr__(self, "relief_readout", tuple(float(r) for r in scales))
        if self.relief_into not in RELIEF_INTO:
            raise ModelError(f"architecture relief_into must be one of {', '.join(RELIEF_INTO)}, "
                             f"got {self.relief_into!r}")
        if not isinstance(self.relief_trunk, bool) or not (self.relief_trunk or self.relief_readout):
            raise ModelError(f"architecture relief_trunk must be true or false (false only with a relief_readout), "
                             f"got {self.relief_trunk!r}")

    def to_dict(self) -> dict:
        """The card's ``architecture.layers``; ``relief_readout``, ``relief_into`` and
        ``relief_trunk`` only when there is a readout (so a card without it is byte for byte as
        before the option)."""
        data = asdict(self)
        if self.relief_readout:
            data["relief_readout"] = list(self.relief_readout)
        else:
            del data["relief_readout"], data["relief_into"], data["relief_trunk"]
        return data

    @classmethod
    def from_dict(cls, data: object) -> FourierArchitecture:
        """From a card's ``architecture.layers`` (without ``relief_readout``: none; without
        ``relief_into``: dense2; without ``relief_trunk``: true)."""
        if isinstance(data, dict):
            data = {"relief_readout": [], "relief_into": "dense2", "relief_trunk": True, **data}
        architecture = super().from_dict(data)
        assert isinstance(architecture, FourierArchitecture)
        return architecture

    @property
    def coefficients(self) -> int:
        """J = 2M + 1, the coefficients of z(θ) per cell."""
        return 2 * self.harmonics + 1

    def min_window(self) -> int:
        """The narrowest window: a footprint window of :data:`MIN_WINDOW` cells plus the reach."""
        return MIN_WINDOW + 2 * self.reach


def heading_basis(yaw: np.ndarray | float, harmonics: int) -> np.ndarray:
    """float64 ``[..., 2M + 1]``: ``1, cos θ, sin θ, …, cos Mθ, sin Mθ`` at headings ``yaw``
    (radians): z(θ) is this row times the coefficients. One rule for every path (costmaps,
    single poses, training), so the same heading gives the same bits."""
    yaw = np.asarray(yaw, dtype=np.float64)
    columns = [np.ones_like(yaw)]
    for m in range(1, harmonics + 1):
        columns += [np.cos(m * yaw), np.sin(m * yaw)]
    return np.stack(columns, axis=-1)


def readout_kernels(reach: int, harmonics: int) -> np.ndarray:
    """float64 ``[2M + 1, G, 2G + 1, 2G + 1]``: kernel ``[j, g - 1]`` maps readout ``h_g`` on the
    ``(2G + 1)²`` positions around a cell (row offset first, ``G`` the centre) to coefficient
    ``j`` of its degree-M Fourier series around the circle of radius ``g``: the mean over
    :data:`READOUT_SAMPLES` equally spaced headings φ of ``h_g`` at ``g·(cos φ, sin φ)``
    (bilinear over the positions around it; only those of positive weight take part) times
    ``heading_basis(φ)`` (× 2 for the harmonics m ≥ 1)."""
    count = 2 * harmonics + 1
    kernels = np.zeros((count, reach, 2 * reach + 1, 2 * reach + 1))
    weights = np.array([1.0] + [2.0] * (count - 1)) / READOUT_SAMPLES
    for g in range(1, reach + 1):
        for n in range(READOUT_SAMPLES):
            phi = 2.0 * np.pi * n / READOUT_SAMPLES
            c, s = np.cos(phi), np.sin(phi)
            row, col = g * (0.0 if abs(s) < AXIS_EPSILON else s), g * (0.0 if abs(c) < AXIS_EPSILON else c)
            r0, c0 = int(np.floor(row)), int(np.floor(col))
            t, u = row - r0, col - c0
            basis = heading_basis(phi, harmonics) * weights
            for dr, dc, weight in ((0, 0, (1 - t) * (1 - u)), (0, 1, (1 - t) * u), (1, 0, t * (1 - u)), (1, 1, t * u)):
                if weight > 0:
                    kernels[:, g - 1, reach + r0 + dr, reach + c0 + dc] += weight * basis
    return kernels


def relief_terms(relief: torch.Tensor, footprint_corners: int, scales: torch.Tensor) -> torch.Tensor:
    """The relief readout's inputs of layer 13: ``relief`` ``[N, 1, h, w]``, the relief feature on a
    grid of corners (a window's, a crop's or a map tile's), → ``[N, S, h − n + 1, w − n + 1]`` for
    footprint windows of ``n = footprint_corners`` corners, position ``(i, j)`` the footprint window
    whose first corner is ``(i, j)`` (layer 9's grid): ``1 / (1 + (R / r_s)²)`` of the relief ``R``
    at the window's centre (its middle corner, or for an even count the mean of its middle 2 × 2)
    for each scale ``r_s`` of ``scales`` ``[S]`` (feature units)."""
    even = footprint_corners % 2 == 0
    centre = F.avg_pool2d(relief, 2, stride=1) if even else relief
    first = (footprint_corners - 1) // 2
    rows, cols = relief.shape[2] - footprint_corners + 1, relief.shape[3] - footprint_corners + 1
    ratio = centre[:, :, first:first + rows, first:first + cols] / scales.view(1, -1, 1, 1)
    return 1.0 / (1.0 + ratio * ratio)


class BoxAverage(nn.Module):
    """Layer 9: ``[N, C, h, w] → [N, C, 2G + 1, 2G + 1]``, the mean of each channel over each
    ``(h − 2G) × (w − 2G)`` box (stride 1): the global average pooling of every footprint
    window within ``G`` positions of the centre. ``G = 0`` is global average pooling."""

    def __init__(self, reach: int) -> None:
        super().__init__()
        self.reach = reach

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        rows, cols = x.shape[2] - 2 * self.reach, x.shape[3] - 2 * self.reach
        if rows < 1 or cols < 1:
            raise ModelError(f"a window of {x.shape[2]} × {x.shape[3]} conv2 positions is too small for reach "
                             f"{self.reach}")
        return nn.functional.avg_pool2d(x, (rows, cols), stride=1)


class FourierNet(TrunkNet):
    """The heading-aware regressor for feature channels ``features`` (module docstring);
    ``adapter_from`` as in :class:`~costmodel.model.network.CostNet`."""

    architecture: FourierArchitecture
    kernels: torch.Tensor

    def __init__(self, features: Sequence[str], architecture: FourierArchitecture = FourierArchitecture(),
                 adapter_from: Sequence[str] | None = None) -> None:
        if not isinstance(architecture, FourierArchitecture):
            raise ModelError("a Fourier network needs a FourierArchitecture")
        a = architecture
        if a.relief_readout and RELIEF not in features:
            raise ModelError(f"a relief readout reads the layer {RELIEF}: the model's channels must hold it")
        super().__init__(features, a, adapter_from, pool=BoxAverage(a.reach), pooled=a.conv2,
                         outputs=a.coefficients + a.reach, extra_inputs={a.relief_into: len(a.relief_readout)})
        # fixed stencils, not weights: not in the state dict (the artifact holds weights only)
        self.register_buffer("kernels", torch.from_numpy(readout_kernels(a.reach, a.harmonics)).float(),
                             persistent=False)
        scale = DEFAULT_SCALES[RELIEF]       # the relief feature's units: metres × this
        self.register_buffer("relief_scales", torch.tensor([r * scale for r in a.relief_readout]),
                             persistent=False)
        # without relief_trunk, conv1 sees the relief feature as 0 (its weights for it stay unused)
        mask = torch.ones(1, len(self.features), 1, 1)
        if not a.relief_trunk:
            mask[0, self.features.index(RELIEF)] = 0.0
        self.register_buffer("trunk_mask", mask, persistent=False)

    def layer_input(self, name: str, hidden: torch.Tensor, features: torch.Tensor,
                    footprint_corners: int) -> torch.Tensor:
        """Layer ``name``'s input at every position of layer 9's grid: the previous layer's outputs
        ``hidden`` ``[N, C, h, w]``, and where the relief readout enters (``relief_into``) also its
        :func:`relief_terms` of the (adapted) input ``features``, for footprint windows of
        ``footprint_corners`` corners."""
        if not self.architecture.relief_readout or name != self.architecture.relief_into:
            return hidden
        index = self.features.index(RELIEF)
        terms = relief_terms(features[:, index:index + 1], footprint_corners, self.relief_scales)
        return torch.cat([hidden, terms.to(hidden.dtype)], dim=1)

    def trunk_input(self, features: torch.Tensor) -> torch.Tensor:
        """Layer 1's input from the (adapted) input ``features``: without ``relief_trunk`` the relief
        feature zeroed (so only the readout reads it), else ``features`` themselves."""
        return features if self.architecture.relief_trunk else features * self.trunk_mask

    def relief_row(self) -> tuple[torch.Tensor, torch.Tensor]:
        """``(weight [1, C_in, 1, 1], bias [1])``: the relief feature of layer 1's input from the
        network's own input features — the adapter's row when there is one (whole-map scoring
        folds the adapter away)."""
        index = self.features.index(RELIEF)
        if self.adapter is not None:
            return self.adapter.weight[index:index + 1].detach(), self.adapter.bias[index:index + 1].detach()
        weight = torch.zeros(1, len(self.features), 1, 1)
        weight[0, index] = 1.0
        return weight, torch.zeros(1)

    def outputs(self, x: torch.Tensor) -> torch.Tensor:
        """``[N, C_in, w-1, w-1]`` window features → ``[N, 2M + 1 + G, 2G + 1, 2G + 1]``, layer 13
        at every footprint window within ``G`` cells of the centre."""
        if self.adapter is not None:
            x = self.adapter(x)
        features, footprint = x, x.shape[-1] - 2 * self.architecture.reach
        x = self.trunk_input(x)
        for _, name, layer in self.layer_list():
            x = self.layer_input(name, x, features, footprint)
            # the dense layers act on each position's channels: as 1 × 1 convolutions
            x = (nn.functional.conv2d(x, layer.weight[:, :, None, None], layer.bias) if isinstance(layer, nn.Linear)
                 else layer(x))
        return x

    def coefficients(self, x: torch.Tensor) -> torch.Tensor:
        """``[N, C_in, w-1, w-1]`` window features → ``[N, 2M + 1]`` coefficients of z(θ): the
        centre's own plus the readout circles'."""
        out = self.outputs(x)
        count, reach = self.architecture.coefficients, self.architecture.reach
        own = out[:, :count, reach, reach]
        if reach == 0:
            return own
        return own + torch.einsum("ngab,jgab->nj", out[:, count:], self.kernels)

    def raw_log_cost(self, x: torch.Tensor, basis: torch.Tensor) -> torch.Tensor:
        """Unadjusted log-costs ``[N]`` of windows ``x`` at the headings whose
        :func:`heading_basis` rows are ``basis`` ``[N, 2M + 1]``."""
        return (self.coefficients(x) * basis.to(x.dtype)).sum(dim=1)

    def forward(self, x: torch.Tensor, basis: torch.Tensor) -> torch.Tensor:
        """Costs ``[N]`` in ``(0, c_max)`` of windows ``x`` at headings given by ``basis``."""
        return self.architecture.adjust(self.raw_log_cost(x, basis))


@dataclass(frozen=True)
class HeadingDesign:
    """A robot's heading-aware model: its footprint window (``RobotProfile.window_m``), widened
    by ``reach_m`` on every side for the readout, ``harmonics`` as :class:`FourierArchitecture`."""

    reach_m: float
    harmonics: int


# Chosen by leave-terrain-out cross-validation on design pools of simulated training terrain
# that no protocol or bench uses (docs/model.md, "The heading-aware regressor"): for scarab2's
# velocity M = 2 with reach 3 cells measured 0.580 x the constant's RMSE, M = 4 with reach 4
# 0.612 (and M = 2 beat M = 4 in the readout's earlier form too); spot and others take
# scarab2's design (spot's one cross-validated configuration: angle 0.582 x the constant,
# worse than the map-frame terrex-cnn-v1's 0.496 x, so spot's default stays that).
HEADING_DESIGNS = {
    "scarab2": HeadingDesign(reach_m=0.225, harmonics=2),
}
DEFAULT_DESIGN = HeadingDesign(reach_m=0.225, harmonics=2)


def heading_design(profile) -> tuple[int, FourierArchitecture]:
    """``(window in cells, architecture)`` of the heading-aware model of ``profile`` (a
    ``costmodel.core.robots.RobotProfile``): its design of :data:`HEADING_DESIGNS`."""
    design = HEADING_DESIGNS.get(profile.name, DEFAULT_DESIGN)
    reach = min(MAX_REACH, round(design.reach_m / profile.resolution))
    architecture = FourierArchitecture(harmonics=design.harmonics, reach=reach)
    return max(profile.window, MIN_WINDOW) + 2 * reach, architecture
