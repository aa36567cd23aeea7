"""An ensemble's members as one model and back (``costmodel.model.ensemble``: the network, its
mean and σ): a :class:`~costmodel.model.cost_model.CostModel` of ``terrex-cnn-v1`` members, a
:class:`~costmodel.model.heading_model.HeadingModel` of ``terrex-fourier-v1`` ones (σ per
heading bin), a :class:`~costmodel.model.residual.ResidualModel` of ``terrex-residual-v1`` ones
(one linear part, which every member must share: it is part of the card's ``architecture``)."""

from __future__ import annotations

from collections.abc import Sequence
from typing import TypeVar

from costmodel.core.errors import TerrexError
from costmodel.model.artifact import make_card_like
from costmodel.model.cost_model import CostModel
from costmodel.model.ensemble import SIGMA_RULE, EnsembleNet, sigma_floor
from costmodel.model.heading_model import HeadingModel
from costmodel.model.residual import ResidualModel

Model = TypeVar("Model", CostModel, HeadingModel, ResidualModel)

# what every member of one ensemble must share
SHARED = ("robot", "channels", "window", "window_frame", "window_ahead", "headings", "resolution", "cost_method",
          "architecture", "max_unknown_fraction")


def combine(members: Sequence[Model], *, seeds: Sequence[int], name: str | None = None) -> Model:
    """One ensemble model of trained member models (of one robot, cost, channels, window and
    architecture, :data:`SHARED`; of one type, ``CostModel`` or ``HeadingModel``); its card is
    the first member's with the ``ensemble`` field (``costmodel.model.ensemble``) and the union
    of the members' datasets."""
    kind = type(members[0])
    if any(type(member) is not kind for member in members):
        raise TerrexError("ensemble members are models of one architecture")
    first = members[0].card
    for member in members[1:]:
        card = member.card
        for key in SHARED:
            if card[key] != first[key]:
                raise TerrexError(f"ensemble members differ in {key}: {card[key]!r} vs {first[key]!r}")
    cards = [member.card for member in members]
    card = dict(first, name=name or first["name"])
    card["ensemble"] = {
        "members": len(members), "seeds": list(seeds), "sigma_floor": sigma_floor(cards), "sigma": SIGMA_RULE,
        "member_validation": [c["metrics"].get("val") for c in cards],
        "member_fallback": [c["training"].get("fallback", {}).get("used", False) for c in cards],
        "member_best_epoch": [c["training"].get("best_epoch") for c in cards]}
    seen, datasets = set(), []
    for c in cards:
        for entry in c["datasets"]:
            if entry["sha256"] not in seen:
                seen.add(entry["sha256"])
                datasets.append({**entry, "role": "train"})
    card["datasets"] = datasets
    network = EnsembleNet([member.network for member in members])
    return kind(network, make_card_like(network, card))


def member_models(model: Model) -> list[Model]:
    """The members of an ensemble model as single models (one model: itself)."""
    if model.members == 1:
        return [model]
    card = {key: value for key, value in model.card.items() if key != "ensemble"}
    return [type(model)(net, card) for net in model.network.members]
