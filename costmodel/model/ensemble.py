"""Ensembles of cost models: a per-cell mean and an uncertainty σ.

``train_ensemble`` trains ``M`` members with the training recipe, member ``k`` with seed
``seed + k`` — its own initialisation, batch order and, above all, its own validation
terrains (``costmodel.learn.training.validation_split`` draws them with the seed), so the members
together learn from every terrain and disagree where the data leave the cost open. The
members train in parallel worker processes (one torch thread each).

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
import multiprocessing
import queue
import threading
from collections.abc import Callable, Sequence
from concurrent.futures import ProcessPoolExecutor

import numpy as np
import torch
from torch import nn

from costmodel.core.errors import ModelError, TerrexError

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

    def member_costs(self, x: torch.Tensor) -> torch.Tensor:
        """``[M, N]`` costs of each member."""
        return torch.stack([member(x) for member in self.members])

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return self.member_costs(x).mean(dim=0)


def sigma(member_costs: np.ndarray, floor: float) -> np.ndarray:
    """σ of an ensemble from its members' costs ``[M, ...]`` (module docstring), float32."""
    spread = np.var(np.asarray(member_costs, dtype=np.float64), axis=0, ddof=1)
    return np.sqrt(spread + floor * floor).astype(np.float32)


def sigma_floor(member_cards: Sequence[dict]) -> float:
    """``floor`` from the members' cards: the root of the mean of their validation MSE (0 when
    no member had validation runs)."""
    errors = [card["metrics"]["val"]["rmse"] ** 2 for card in member_cards if card["metrics"].get("val")]
    return float(math.sqrt(np.mean(errors))) if errors else 0.0


def combine(members: Sequence, *, seeds: Sequence[int], name: str | None = None):
    """One ensemble :class:`~costmodel.model.cost_model.CostModel` of trained member models (of one
    robot, cost, channels, window and architecture); its card is the first member's with the
    ``ensemble`` field (module docstring) and the union of the members' datasets."""
    from costmodel.model.cost_model import CostModel

    first = members[0].card
    for member in members[1:]:
        card = member.card
        for key in ("robot", "channels", "window", "window_frame", "window_ahead", "headings", "resolution",
                    "cost_method", "architecture", "max_unknown_fraction"):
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
    from costmodel.model.artifact import make_card_like

    return CostModel(network, make_card_like(network, card))


def _init_worker() -> None:
    torch.set_num_threads(1)
    torch.set_num_interop_threads(1)


def _train_member(arguments: tuple) -> object:
    runs, kwargs, member, events = arguments
    from costmodel.learn.training import train

    def progress(entry: dict) -> None:
        if events is not None:
            events.put((member, entry))

    return train(runs, progress=progress, **kwargs)


def _train_seeded(shared: tuple, seed: int) -> object:
    """One member, trained as a task of a parallel training map."""
    from costmodel.learn.training import train

    runs, kwargs = shared
    return train(runs, seed=seed, **kwargs)


def train_ensemble(runs: list, *, members: int, workers: int = 2, seed: int = 0,
                   progress: Callable[[dict], None] | None = None, **train_kwargs):
    """An ensemble of ``members`` models trained by ``costmodel.train(runs, seed=seed + k,
    **train_kwargs)``, ``workers`` at a time in worker processes (1: in this process); where a
    parallel training map is in force (``costmodel.learn.parallel``: a Ray cluster), each member
    is one of its tasks instead. ``progress`` gets each member's epoch dicts with ``member``
    (0-based) added (through a parallel map: its last epoch's, as it finishes). Returns the
    combined :class:`~costmodel.model.cost_model.CostModel` (:func:`combine`)."""
    if isinstance(members, bool) or not isinstance(members, int) or members < 2:
        raise TerrexError(f"an ensemble needs at least 2 members, got {members!r}")
    if isinstance(workers, bool) or not isinstance(workers, int) or workers < 1:
        raise TerrexError(f"workers must be a positive integer, got {workers!r}")
    if train_kwargs.get("val_runs") is not None:
        raise TerrexError("ensemble members draw their own validation terrains; do not pass val_runs")
    seeds = [seed + k for k in range(members)]
    from costmodel.learn.parallel import training_map

    mapper = training_map()
    if mapper.parallel:
        from costmodel.learn.transfer.api import final_entry

        finished = (lambda k, model: progress({**final_entry(model), "member": k})) if progress else None
        trained = mapper.map(_train_seeded, (runs, train_kwargs), seeds, on_done=finished)
        return combine(trained, seeds=seeds, name=train_kwargs.get("name"))
    if workers == 1:
        from costmodel.learn.training import train

        trained = [train(runs, seed=s, progress=(lambda e, k=k: progress({**e, "member": k})) if progress else None,
                         **train_kwargs) for k, s in enumerate(seeds)]
        return combine(trained, seeds=seeds, name=train_kwargs.get("name"))
    context = multiprocessing.get_context("spawn")
    with context.Manager() as manager:
        events = manager.Queue() if progress else None
        stop = threading.Event()

        def relay() -> None:
            while not stop.is_set() or (events is not None and not events.empty()):
                try:
                    member, entry = events.get(timeout=0.1)
                except queue.Empty:
                    continue
                progress({**entry, "member": member})

        relayer = threading.Thread(target=relay, daemon=True) if progress else None
        if relayer:
            relayer.start()
        try:
            with ProcessPoolExecutor(max_workers=min(workers, members), mp_context=context,
                                     initializer=_init_worker) as pool:
                trained = list(pool.map(_train_member, [(runs, {**train_kwargs, "seed": s}, k, events)
                                                        for k, s in enumerate(seeds)]))
        finally:
            stop.set()
            if relayer:
                relayer.join()
    return combine(trained, seeds=seeds, name=train_kwargs.get("name"))


def member_models(model) -> list:
    """The members of an ensemble :class:`~costmodel.model.cost_model.CostModel` as single models (one
    model: itself)."""
    from costmodel.model.cost_model import CostModel

    if model.members == 1:
        return [model]
    card = {key: value for key, value in model.card.items() if key != "ensemble"}
    return [CostModel(net, card) for net in model.network.members]


def pose_predictions_sigma(model, run) -> tuple[np.ndarray, np.ndarray | None]:
    """``(mean, σ)`` of the model at each pose of ``run`` (``costmodel.learn.training.pose_predictions``
    per member); σ None for a single model."""
    from costmodel.learn.training import pose_predictions

    if model.members == 1:
        return pose_predictions(model, run), None
    costs = np.stack([pose_predictions(member, run) for member in member_models(model)])
    return costs.mean(axis=0).astype(np.float32), sigma(costs, model.card["ensemble"]["sigma_floor"])
