"""Ensembles of cost networks: one network of ``M`` members, a per-cell mean and an uncertainty σ.

The members are trained by ``costmodel.learn.ensembles.train_ensemble`` (member ``k`` with
seed ``seed + k``: its own initialisation, batch order and, above all, its own validation
terrains), so they together learn from every terrain and disagree where the data leave the
cost open. ``costmodel.model.members`` makes one :class:`~costmodel.model.cost_model.CostModel`
of them and splits one back into its members.

The ensemble predicts the members' mean, and

    σ = sqrt(var_members + floor²),   floor² = mean over members of their validation MSE

``var_members`` (the sample variance over members, ``ddof = 1``) is the models' disagreement —
large on terrain unlike the training terrain; ``floor`` is the error a member makes on
terrain it did not train on (its validation terrains), which no disagreement shows: the cost
of a pose also depends on things the map does not hold (docs/model.md measures how often
the measured cost lies within ±2σ on held-out terrain).

An ensemble is one artifact: the members' tensors in one safetensors file under
``members.<k>.``, and the card's ``ensemble`` field (members, seeds, floor, each member's
validation scores and fall-back).
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np
import torch
from torch import nn

from costmodel.core.errors import ModelError

SIGMA_RULE = "sqrt(var_members + floor^2), floor^2 = mean of the members' validation MSE"


class EnsembleNet(nn.Module):
    """``M`` cost networks of one architecture and input; ``forward`` is their mean cost."""

    def __init__(self, members: Sequence[nn.Module]) -> None:
        super().__init__()
        if len(members) < 2:
            raise ModelError(f"an ensemble needs at least 2 members, got {len(members)}")
        self.members = nn.ModuleList(members)

    # what callers read of a single network: the first member's (all members share them)
    @property
    def features(self) -> list[str]:
        return self.members[0].features

    @property
    def architecture(self):
        return self.members[0].architecture

    @property
    def input_channels(self) -> list[str]:
        return self.members[0].input_channels

    @property
    def adapter(self):
        return self.members[0].adapter

    @property
    def adapter_from(self):
        return self.members[0].adapter_from

    def member_costs(self, x: torch.Tensor, *heading: torch.Tensor) -> torch.Tensor:
        """``[M, N]`` costs of each member (``heading``: a heading-aware member's basis rows,
        ``costmodel.learn.metrics.heading_inputs``)."""
        return torch.stack([member(x, *heading) for member in self.members])

    def forward(self, x: torch.Tensor, *heading: torch.Tensor) -> torch.Tensor:
        return self.member_costs(x, *heading).mean(dim=0)


def sigma(member_costs: np.ndarray, floor: float) -> np.ndarray:
    """σ of an ensemble from its members' costs ``[M, ...]`` (module docstring), float32."""
    return sigma_of_spread(np.var(np.asarray(member_costs, dtype=np.float64), axis=0, ddof=1), floor)


def sigma_of_spread(spread: np.ndarray, floor: float) -> np.ndarray:
    """σ from the members' sample variance ``spread`` (``ddof = 1``) and the ``floor``, float32."""
    return np.sqrt(spread + floor * floor).astype(np.float32)


def sigma_floor(member_cards: Sequence[dict]) -> float:
    """``floor`` from the members' cards: the root of the mean of their validation MSE (0 when
    no member had validation runs)."""
    errors = [card["metrics"]["val"]["rmse"] ** 2 for card in member_cards if card["metrics"].get("val")]
    return float(math.sqrt(np.mean(errors))) if errors else 0.0
