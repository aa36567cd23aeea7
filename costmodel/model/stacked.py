"""A traversability classifier whose P(not traversable) is a **logistic stack** of its network's
score and the heading-aware geometric features (issue 28): per member ``m``

    P_m(cell, θ) = σ(a · z_m(cell, θ) + w · f(cell, θ) + b),   z_m = log(artanh(p_m)),

with ``p_m`` the member network's own output (``costmodel.learn.classify``: ``p = tanh(exp(z))``,
its Platt map folded in), ``f`` the nine features of ``costmodel.model.heading_features`` (the
footprint's slopes and roughness, the steps ahead, …: map-frame fields once per map, a few
bilinear reads per cell and heading) and ``σ`` the logistic function; the model's P is the
members' mean, an ensemble's σ their spread (``costmodel.model.ensemble``). ``a``, ``w`` and
``b`` are **data** in the card's ``stack`` block (numbers, never code; fitted by
``costmodel.learn.stacking`` on the members' out-of-fold validation poses):
``{"id": "terrex-stack-v1", "score": "log(artanh(p))", "score_weight": a, "linear": the
``costmodel.model.linear_head`` block of w, b (``level`` 0) and the robot's footprint}``.

Both scoring paths do the same arithmetic: :meth:`StackedClassifier.score_cells` (a cell's
window alone, the features at the pose's continuous yaw) and :meth:`StackedClassifier.costmap_layers`
(every cell and heading bin at once: a heading-aware network's coefficient map and the features
in one pass, ``costmodel.model.stack_dense``; a window network's dense ``[K, H, W]`` P and the
features' linear part by ``costmodel.model.residual.linear_bins``), equal at each bin's heading
to 1e-4 (tested).
A network of one heading bin (a map-frame ``terrex-cnn-v1``) may only weigh heading-free features
(:data:`HEADING_FREE`), so its costmap keeps its one bin. A card without a ``stack`` block is the
network's P as it is (``costmodel.model.loading``).
"""

from __future__ import annotations

import copy
import math
import os
from collections.abc import Iterator, Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from scipy.special import expit

from costmodel.core.errors import ModelError
from costmodel.core.terrain_map import TerrainMap
from costmodel.core.traversability import TRAVERSABLE
from costmodel.model.artifact import load_network, write_artifact
from costmodel.model.card_checks import validate_card
from costmodel.model.card_view import CardView
from costmodel.model.cost_model import CostModel
from costmodel.model.ensemble import sigma as ensemble_sigma
from costmodel.model.fourier import FOURIER_ID, heading_basis
from costmodel.model.heading_features import FEATURES
from costmodel.model.heading_model import HeadingModel
from costmodel.model.linear_head import MAX_COEFFICIENT, LinearHead
from costmodel.model.members import member_models
from costmodel.model.network import ARCHITECTURE_ID, MIN_LOG_COST
from costmodel.model.oriented import bin_heading, costmap_request, select_heading
from costmodel.model.residual import linear_bins
from costmodel.model.stack_dense import roughness_linear, stack_fields, stack_logits

STACK_ID = "terrex-stack-v1"
SCORE = "log(artanh(p))"
HEADING_FREE = ("roughness",)      # of FEATURES, the ones that do not depend on the heading
# p is clipped into (0, 1) before its score is taken: the float32 output's extremes
P_FLOOR, P_CEILING = 1e-30, 1.0 - 2.0 ** -24
# the scores a network's float32 P gives: its output adjustment clamps z below, float32 rounds P to 1 above
Z_FLOOR, Z_CEILING = MIN_LOG_COST, math.log(math.atanh(P_CEILING))


def network_score(p: np.ndarray) -> np.ndarray:
    """``z = log(artanh(p))`` of a classifier network's P (NaN stays NaN), in ``p``'s float type."""
    q = np.clip(p, P_FLOOR, P_CEILING)
    np.arctanh(q, out=q)
    return np.log(q, out=q)


@dataclass(frozen=True)
class StackHead:
    """``a`` (the score's weight) and the linear part ``w · f + b`` of a stack (module docstring)."""

    score_weight: float
    linear: LinearHead

    @classmethod
    def from_card(cls, card: dict) -> StackHead:
        """The stack a card's ``stack`` block declares; a clear ModelError for anything that does
        not fit (module docstring), for a card that is not a classifier's, and for heading-dependent
        weights on a network of one heading bin."""
        block = card.get("stack")
        if not isinstance(block, dict) or block.get("id") != STACK_ID or block.get("score") != SCORE:
            raise ModelError(f"model card stack must be a {STACK_ID!r} block of score {SCORE!r}")
        if card["cost_method"] != TRAVERSABLE:
            raise ModelError(f"a stack calibrates a traversability classifier, not a {card['cost_method']!r} model")
        weight = block.get("score_weight")
        if isinstance(weight, bool) or not isinstance(weight, (int, float)) or not abs(weight) <= MAX_COEFFICIENT:
            raise ModelError(f"model card stack.score_weight must be a finite number within ±{MAX_COEFFICIENT:g}")
        try:
            linear = LinearHead.from_card({"architecture": {"linear": block.get("linear")}})
        except ModelError as exc:
            raise ModelError(f"model card stack: {exc}") from None
        if linear.level != 0:
            raise ModelError("model card stack.linear.level must be 0 (a stack shifts no level)")
        return cls(float(weight), linear)

    def to_dict(self) -> dict:
        """The card's ``stack`` block."""
        return {"id": STACK_ID, "score": SCORE, "score_weight": self.score_weight, "linear": self.linear.to_dict()}

    @property
    def heading_free(self) -> bool:
        """Only :data:`HEADING_FREE` features have weight: the same P at every heading."""
        return all(w == 0 for name, w in zip(FEATURES, self.linear.weights) if name not in HEADING_FREE)

    def logit(self, score: np.ndarray, linear: np.ndarray) -> np.ndarray:
        """``a · z + w · f + b`` of network scores ``z`` (:func:`network_score`; changed in place and
        returned: a costmap's are large) given the linear part ``linear`` (broadcast)."""
        score *= np.asarray(self.score_weight, dtype=score.dtype)
        score += linear
        return score

    def probability(self, p: np.ndarray, linear: np.ndarray) -> np.ndarray:
        """The stacked P of network outputs ``p`` given the linear part ``linear`` (broadcast)."""
        out = self.logit(network_score(p), linear)
        return expit(out, out=out)


def member_scores(member: CostModel, terrain: TerrainMap, bins: list[int], count: int, heading: str | int,
                  device: str | None) -> np.ndarray:
    """A window network's scores ``z`` (:func:`network_score` of its costmap) of every cell at the
    bins ``bins`` (of ``count``, as the ``heading`` selection asks them), float32 ``[B, H, W]``, NaN
    where not scored."""
    selection = heading if isinstance(heading, int) and not isinstance(heading, bool) else "all"
    p = member.costmap_layers(terrain, heading=selection, layers=("mean",), headings=count, device=device)["mean"]
    return network_score(p.reshape(len(bins), *terrain.shape))


def base_model(network, card: dict) -> CostModel | HeadingModel:
    """The classifier a stacked card's network is, scored as it is (the card without its stack)."""
    kind = card["architecture"]["id"]
    plain = {key: value for key, value in card.items() if key != "stack"}
    if kind == ARCHITECTURE_ID:
        return CostModel(network, plain)
    if kind == FOURIER_ID:
        return HeadingModel(network, plain)
    raise ModelError(f"a stack calibrates a {ARCHITECTURE_ID} or {FOURIER_ID} classifier, not {kind!r}")


class StackedClassifier(CardView):
    """A traversability classifier (``terrex-cnn-v1`` or ``terrex-fourier-v1``, one network or an
    ensemble) with its card's stack (module docstring); a ``costmodel.model.costmaps.ScoringModel``."""

    def __init__(self, network, card: dict) -> None:
        card = validate_card(copy.deepcopy(card))
        self.head = StackHead.from_card(card)
        self.base = base_model(network, card)
        if self.base.headings == 1 and not self.head.heading_free:
            raise ModelError(f"model {card['name']!r} has one heading bin: its stack may weigh only "
                             f"{', '.join(HEADING_FREE)}")
        self.network = self.base.network
        self._members: list[CostModel | HeadingModel] = list(
            member_models(self.base) if isinstance(self.base, CostModel) else member_models(self.base))
        self._card = card

    @property
    def headings(self) -> int:
        """K, the heading bins of the model's costmaps by default (the network's)."""
        return self.base.headings

    @property
    def window_frame(self) -> str:
        return self.base.window_frame

    @property
    def window_ahead(self) -> int:
        return self.base.window_ahead

    @property
    def members(self) -> int:
        """Networks in the model: the ensemble's size, 1 for a single network."""
        return self.base.members

    @property
    def layer_names(self) -> tuple[str, ...]:
        """``"mean"`` (P) and an ensemble's ``"sigma"``."""
        return self.base.layer_names

    def member_cells(self, terrain: TerrainMap, rows: np.ndarray, cols: np.ndarray,
                     yaw: np.ndarray | float | None = None) -> np.ndarray:
        """Each member's stacked P of cells ``(rows[k], cols[k])`` at headings ``yaw`` (radians
        counter-clockwise from +x, one per cell or one for all; None only where the network and
        the stack need none): float64 ``[M, N]``, NaN where the network's window cannot be scored."""
        p = np.stack([member.score_cells(terrain, rows, cols, yaw)   # checks the map, cells and yaw
                      for member in self._members]).astype(np.float64)
        if yaw is None and not self.head.heading_free:
            raise ModelError(f"model {self.name!r} weighs heading-dependent features: score_cells needs the yaw")
        angles = np.broadcast_to(np.asarray(0.0 if yaw is None else yaw, dtype=np.float64), p.shape[1:])
        linear = np.full(p.shape[1:], np.nan)
        scored = np.flatnonzero(np.isfinite(p).all(axis=0))
        if scored.size:
            fields = self.head.linear.fields(terrain)
            linear[scored] = self.head.linear.at(fields, np.asarray(rows)[scored], np.asarray(cols)[scored],
                                                 angles[scored])
        return self.head.probability(p, linear)

    def score_cells(self, terrain: TerrainMap, rows: np.ndarray, cols: np.ndarray,
                    yaw: np.ndarray | float | None = None) -> np.ndarray:
        """P(not traversable) of each cell at heading ``yaw`` from its window alone (the members'
        mean of :meth:`member_cells`): float32 ``[N]``, NaN where the window cannot be scored."""
        return self.member_cells(terrain, rows, cols, yaw).mean(axis=0).astype(np.float32)

    def costmap(self, terrain: TerrainMap, *, heading: str | int = "min", layer: str = "mean",
                headings: int | None = None, device: str | None = None) -> np.ndarray:
        """P of every cell (float32, NaN where not scored): ``heading`` ``"min"`` (per cell the
        bin of least P) ``[H, W]``, a bin ``k`` ``[H, W]`` or ``"all"`` ``[K, H, W]``; ``layer``
        ``"mean"`` or an ensemble's ``"sigma"``; ``device`` the networks' torch device."""
        return self.costmap_layers(terrain, heading=heading, layers=(layer,), headings=headings,
                                   device=device)[layer]

    def costmap_layers(self, terrain: TerrainMap, *, heading: str | int = "min", layers: Sequence[str] | None = None,
                       headings: int | None = None, device: str | None = None) -> dict[str, np.ndarray]:
        """The ``layers`` of :meth:`costmap` by name, from one pass of each member's network."""
        names, count, bins = costmap_request(self, terrain, heading, layers, headings)
        if self.members == 1 and heading == "min":
            # σ is monotone: the least P over the bins is σ of the least logit (NaN bins skipped)
            least = next(self._member_logits(terrain, bins, count, heading, True, device))[0]
            return {"mean": expit(least, out=least)}
        member_p = [expit(z, out=z) for z in self._member_logits(terrain, bins, count, heading, False, device)]
        per_bin = [member_p[0] if len(member_p) == 1 else
                   np.stack(member_p).mean(axis=0, dtype=np.float64).astype(np.float32)]
        if "sigma" in names:
            per_bin.append(ensemble_sigma(np.stack(member_p), self._card["ensemble"]["sigma_floor"]))
        selected = select_heading((np.stack([layer[k] for layer in per_bin]) for k in range(len(bins))), heading,
                                  count)
        index = {"mean": 0, "sigma": 1}
        return {name: selected[:, index[name]] if heading == "all" else selected[index[name]] for name in names}

    def _member_logits(self, terrain: TerrainMap, bins: list[int], count: int, heading: str | int, least: bool,
                       device: str | None) -> Iterator[np.ndarray]:
        """Each member's stacked logits of every cell at the bins ``bins`` (of ``count``), float32
        ``[B, H, W]``, or with ``least`` the least over the bins ``[1, H, W]``. A heading-aware
        network's come from its coefficient map in one pass with the features
        (``costmodel.model.stack_dense``: its Fourier series at each bin's heading clipped to the
        scores a float32 P gives — what the pose path reads, without the output's adjustment and
        its inverse); a window network's from its costmap's P and the features' linear part."""
        angles = [bin_heading(k, count) for k in bins]
        fields = linear = None   # made for the first member that needs them, shared by the others
        for member in self._members:
            if isinstance(member, HeadingModel):
                fields = stack_fields(self.head.linear, terrain) if fields is None else fields
                yield stack_logits(fields, self.head.linear, self.head.score_weight,
                                   member.coefficient_map(terrain, device=device),
                                   heading_basis(np.array(angles), member.harmonics), np.array(angles),
                                   (Z_FLOOR, Z_CEILING), least=least)
                continue
            if linear is None:
                linear = (roughness_linear(stack_fields(self.head.linear, terrain), self.head.linear)
                          if self.head.heading_free else linear_bins(self.head.linear, terrain, angles))
            z = self.head.logit(member_scores(member, terrain, bins, count, heading, device), linear)
            yield np.fmin.reduce(z, axis=0, keepdims=True) if least else z

    def save(self, directory: str | os.PathLike) -> Path:
        """Write ``directory/model.safetensors`` and ``directory/card.json``; returns the directory."""
        path, self._card = write_artifact(directory, self.network, self._card)
        return path

    @classmethod
    def from_bytes(cls, weights: bytes, card: dict) -> StackedClassifier:
        """A model from safetensors bytes and a card dict, validated as ``costmodel.load_model`` does."""
        network, card = load_network(weights, card, (ARCHITECTURE_ID, FOURIER_ID))
        return cls(network, card)


def stacked(model: CostModel | HeadingModel, head: StackHead, choice: dict) -> StackedClassifier:
    """``model`` (a classifier, its network's P as it is) with the stack ``head``; ``choice``: the
    record of how it was chosen, kept in the card's ``training.calibration.stack``."""
    card = model.card
    card["stack"] = head.to_dict()
    card["training"]["calibration"] = {**(card["training"].get("calibration") or {}), "stack": choice}
    return StackedClassifier(model.network, card)
