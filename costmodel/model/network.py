"""The CNN cost regressor r(T) → C (thesis Eq. 3, Fig. 6), in the thesis's layer vocabulary.

Input: the corner features (``costmodel.model.features``) of one ``w × w`` window of cells, a tensor
``[N, C_in, w-1, w-1]``; output: ``[N]`` positive costs. Layers, numbered as the thesis counts
them for freezing (Keras order: every convolution, normalisation, activation, pooling, dropout
and dense layer is one; the optional transfer adapter in front is *not* counted and is never
frozen by :meth:`CostNet.freeze_first`):

====  ========  ===============================================  ==========================
 #    name      layer                                            output (w = 8)
====  ========  ===============================================  ==========================
 1    conv1     convolution 3 × 3, C_in → conv1, unpadded        conv1 × 5 × 5
 2    bn1       batch normalisation
 3    prelu1    PReLU (one slope per channel)
 4    pool1     max-pool 2 × 2, stride 1                         conv1 × 4 × 4
 5    conv2     convolution 2 × 2, conv1 → conv2, unpadded       conv2 × 3 × 3
 6    bn2       batch normalisation
 7    prelu2    PReLU
 8    drop2     dropout
 9    gap       global average pooling                           conv2
 10   dense1    dense, conv2 → dense
 11   prelu3    PReLU
 12   drop3     dropout
 13   dense2    dense, dense → 1                                 unadjusted log-cost
====  ========  ===============================================  ==========================

``freeze 4`` freezes the first convolution block (the local feature extractor), ``freeze 8``
both convolution blocks, leaving the dense head trainable — the meaning l = 4 and l = 8 had in
the thesis. Layer 13 gives the log of an *unadjusted* cost; the prediction is that cost
adjusted as the measured ones are (Eq. 9): ``c_max · tanh(exp(dense2) / c_max)``. It is
positive for any input, multiplicative (scale-free, as MAPE weighs relative errors) for costs
well below ``c_max``, and never above ``c_max`` — like every measured cost, so windows unlike
any seen in training cannot extrapolate to absurd costs. ``train`` starts the dense2 bias at
the unadjusted log-cost of the training costs' mean, so training starts at the right scale. The spatial part is fully convolutional and ends in global average pooling, so one
network scores any window ``w ≥ 6`` (``w`` cells → ``w-1`` corners → conv1 ``w-3`` → pool1
``w-4`` → conv2 ``w-5 ≥ 1``) — a teacher trained on Spot's 16-cell windows runs on Scarab II's
8-cell windows. pool1 has stride 1, so the fully convolutional form that scores whole maps
(``costmodel.model.dense``) needs no dilation.
"""

from __future__ import annotations

import math
from collections import OrderedDict
from collections.abc import Sequence
from dataclasses import asdict, dataclass, fields

import torch
from torch import nn

from costmodel.core.errors import ModelError
from costmodel.core.robots import MIN_WINDOW
from costmodel.core.run import C_MAX

ARCHITECTURE_ID = "terrex-cnn-v1"
# Bounds on what a model card may declare (docs/model.md), checked before any network is
# built: at the bounds the network holds ~6 M parameters (24 MB) and a window 128² cells.
MAX_WINDOW = 128
MAX_WIDTH = 1024
# layers 1..13 of the table above, in order: their names in CostNet.body (what freezing counts)
LAYER_NAMES = ("conv1", "bn1", "prelu1", "pool1", "conv2", "bn2", "prelu2", "drop2", "gap",
               "dense1", "prelu3", "drop3", "dense2")
LAYERS = len(LAYER_NAMES)
MAX_C_MAX = 1e6
# Unadjusted log-costs are clamped to this range: exp() stays finite above and, below, a
# cost stays a positive float32 (exp(-30) ~ 1e-13) instead of underflowing to 0.
MIN_LOG_COST, MAX_LOG_COST = -30.0, 30.0


@dataclass(frozen=True)
class Architecture:
    """Widths of the regressor's layers and its dropout rate (recorded in the model card)."""

    conv1: int = 32
    conv2: int = 64
    dense: int = 32
    dropout: float = 0.1
    c_max: float = C_MAX           # the output's ceiling: c_max of Eq. 9 (the runs' c_max)

    def __post_init__(self) -> None:
        for name in ("conv1", "conv2", "dense"):
            value = getattr(self, name)
            if isinstance(value, bool) or not isinstance(value, int) or not 1 <= value <= MAX_WIDTH:
                raise ModelError(f"architecture {name} must be an integer in 1..{MAX_WIDTH}, got {value!r}")
        if (isinstance(self.dropout, bool) or not isinstance(self.dropout, (int, float))
                or not 0.0 <= self.dropout < 1.0):
            raise ModelError(f"architecture dropout must be in [0, 1), got {self.dropout!r}")
        if (isinstance(self.c_max, bool) or not isinstance(self.c_max, (int, float))
                or not 0 < self.c_max <= MAX_C_MAX):
            raise ModelError(f"architecture c_max must be a positive number up to {MAX_C_MAX:g}, got {self.c_max!r}")

    def to_dict(self) -> dict:
        return asdict(self)

    @classmethod
    def from_dict(cls, data: object) -> Architecture:
        """From a card's ``architecture.layers``; a clear error for anything unexpected."""
        if not isinstance(data, dict) or set(data) != {field.name for field in fields(cls)}:
            raise ModelError("card architecture layers must have exactly "
                             f"{', '.join(field.name for field in fields(cls))}; got {data!r}")
        return cls(**data)

    def adjust(self, raw_log_cost: torch.Tensor) -> torch.Tensor:
        """Costs from unadjusted log-costs: ``c_max · tanh(exp(z) / c_max)`` (Eq. 9)."""
        return self.c_max * torch.tanh(torch.exp(raw_log_cost.clamp(MIN_LOG_COST, MAX_LOG_COST)) / self.c_max)

    def raw_log_cost(self, cost: float) -> float:
        """The unadjusted log-cost whose adjusted cost is ``cost`` (0 < cost < c_max; larger
        costs are taken as 0.999 c_max)."""
        return math.log(self.c_max * math.atanh(min(cost / self.c_max, 0.999)))


class GlobalAveragePool(nn.Module):
    """``[N, C, h, w] → [N, C]``: the mean of each channel (Keras GlobalAveragePooling2D)."""

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return x.mean(dim=(2, 3))


def name_aware_adapter(from_channels: Sequence[str], to_channels: Sequence[str]) -> nn.Conv2d:
    """A 1 × 1 convolution ``len(from) → len(to)`` channels: identity between channels of the
    same name, zero elsewhere, zero bias (so a student's shared channels start exactly as the
    teacher saw them, and channels the teacher never had start switched off)."""
    adapter = nn.Conv2d(len(from_channels), len(to_channels), kernel_size=1)
    with torch.no_grad():
        adapter.weight.zero_()
        adapter.bias.zero_()
        for i, name in enumerate(to_channels):
            if name in from_channels:
                adapter.weight[i, list(from_channels).index(name), 0, 0] = 1.0
    return adapter


class TrunkNet(nn.Module):
    """What the cost networks share: the optional name-aware adapter, the 13 layers of the
    table above (layer 9, the pooling, and the width of layer 13 are the subclass's; so are
    ``extra_inputs``, inputs of layer 10 or 13 beside the pooled trunk's or dense1's by layer name,
    e.g. a heading-aware network's relief readout), their numbering for freezing, and the tensor
    inventory an artifact is checked against."""

    def __init__(self, features: Sequence[str], architecture: Architecture, adapter_from: Sequence[str] | None,
                 *, pool: nn.Module, pooled: int, outputs: int,
                 extra_inputs: dict[str, int] | None = None) -> None:
        super().__init__()
        if not features:
            raise ModelError("a cost network needs at least one input feature channel")
        self.features = list(features)
        self.architecture = architecture
        self.adapter_from = list(adapter_from) if adapter_from is not None else None
        self.adapter = (name_aware_adapter(self.adapter_from, self.features)
                        if self.adapter_from is not None else None)
        a = architecture
        extra = extra_inputs or {}
        self.body = nn.Sequential(OrderedDict(zip(LAYER_NAMES, (
            nn.Conv2d(len(self.features), a.conv1, kernel_size=3),
            nn.BatchNorm2d(a.conv1),
            nn.PReLU(a.conv1),
            nn.MaxPool2d(kernel_size=2, stride=1),
            nn.Conv2d(a.conv1, a.conv2, kernel_size=2),
            nn.BatchNorm2d(a.conv2),
            nn.PReLU(a.conv2),
            nn.Dropout(a.dropout),
            pool,
            nn.Linear(pooled + extra.get("dense1", 0), a.dense),
            nn.PReLU(a.dense),
            nn.Dropout(a.dropout),
            nn.Linear(a.dense + extra.get("dense2", 0), outputs),
        ), strict=True)))
        self.frozen_layers = 0

    @property
    def input_channels(self) -> list[str]:
        """Feature channels the network takes, in order (the adapter's input when there is one)."""
        return list(self.adapter_from if self.adapter_from is not None else self.features)

    def outputs(self, x: torch.Tensor) -> torch.Tensor:
        """``[N, C_in, h, w]`` features → ``[N, outputs]``, the output of layer 13."""
        if self.adapter is not None:
            x = self.adapter(x)
        return self.body(x)

    def layer_list(self) -> list[tuple[int, str, nn.Module]]:
        """``(number, name, layer)`` for layers 1..13 in thesis/Keras numbering (no adapter)."""
        return [(number, name, layer) for number, (name, layer) in enumerate(self.body.named_children(), start=1)]

    def freeze_first(self, count: int) -> None:
        """Freeze layers 1..``count`` (their parameters stop training; frozen batch
        normalisation layers stay in inference mode, using their stored statistics). The
        adapter is not counted and stays trainable. ``count = 0`` unfreezes everything."""
        layers = self.layer_list()
        if isinstance(count, bool) or not isinstance(count, int) or not 0 <= count <= len(layers):
            raise ModelError(f"frozen layers must be an integer in 0..{len(layers)}, got {count!r}")
        for number, _, layer in layers:
            for parameter in layer.parameters():
                parameter.requires_grad_(number > count)
        self.frozen_layers = count
        self.train(self.training)

    def train(self, mode: bool = True) -> TrunkNet:
        super().train(mode)
        for number, _, layer in self.layer_list():
            if number <= self.frozen_layers and isinstance(layer, nn.BatchNorm2d):
                layer.eval()
        return self

    def tensor_shapes(self) -> dict[str, tuple[int, ...]]:
        """Name → shape of every tensor in the state dict (what an artifact must hold)."""
        return {name: tuple(tensor.shape) for name, tensor in self.state_dict().items()}


class CostNet(TrunkNet):
    """The regressor for feature channels ``features`` (see the module docstring).

    ``adapter_from``: when given, the network takes these feature channels instead and a
    name-aware 1 × 1 adapter (:func:`name_aware_adapter`) maps them to ``features``.
    """

    def __init__(self, features: Sequence[str], architecture: Architecture = Architecture(),
                 adapter_from: Sequence[str] | None = None) -> None:
        super().__init__(features, architecture, adapter_from, pool=GlobalAveragePool(),
                         pooled=architecture.conv2, outputs=1)

    def raw_log_cost(self, x: torch.Tensor) -> torch.Tensor:
        """``[N, C_in, h, w]`` features → ``[N]`` unadjusted log-costs (the output of layer 13)."""
        return self.outputs(x).squeeze(1)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        """``[N, C_in, w-1, w-1]`` window features → ``[N]`` costs in ``(0, c_max)``."""
        return self.architecture.adjust(self.raw_log_cost(x))


def check_window(window: int) -> int:
    """``window`` as an int in :data:`MIN_WINDOW`..:data:`MAX_WINDOW` cells; a clear error otherwise."""
    if isinstance(window, bool) or not isinstance(window, int) or not MIN_WINDOW <= window <= MAX_WINDOW:
        raise ModelError(f"window must be an integer of {MIN_WINDOW} to {MAX_WINDOW} cells, got {window!r}")
    return window
