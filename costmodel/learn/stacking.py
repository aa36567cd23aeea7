"""Choosing and fitting a traversability classifier's stack (``costmodel.model.stacked``) on
its members' out-of-fold validation poses (issue 28), on training terrain only.

Each member's validation runs are terrain it did not train on (``costmodel.learn.splits``, drawn
with its seed as its training drew them). At every labelled pose of them the member's score
``z = log(artanh(p))`` (``p`` its network's P as saved: its own or the pooled Platt map folded
in) and the pose's heading-aware features (``costmodel.model.heading_features``, at the pose's
cell and yaw: the arithmetic of every scoring path) are pooled over the members. Candidates
(:data:`CANDIDATES`), each fitted on the pooled poses:

* ``platt``: the network's P as it is (the stack not used); re-fitted ``z → z / T + b`` under the
  comparison below, so that it is scored out of sample like the others;
* ``stack_roughness``: logistic regression on ``[z, roughness]``;
* ``stack``: logistic regression on ``[z, the seven features of the fitted linear baseline]``
  (``costmodel.experiments.geometric``'s names: the footprint's slopes and roughness, the steps,
  slope and roughness ahead), only for a network with heading bins.

(``costmodel.learn.logistic.Logistic``: standardised inputs, a small ridge.) **The choice**: every
validation terrain left out in turn, each candidate fitted on the other terrains' poses and scored
on its poses; the lowest Brier score over all left-out poses wins (ties to ``platt``); with fewer
than two validation terrains, or without both classes, ``platt``. These are the three maps of
round 9's post-hoc measurement (docs/results.md "Round 9: the Pioneer — a logistic stack"), now
on the features the product computes densely.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass
from typing import Protocol

import numpy as np

from costmodel.core.resample import runs_at_resolution
from costmodel.core.run import Run
from costmodel.core.traversability import TRAVERSABLE, with_label
from costmodel.learn.classify import fit_calibration, probability
from costmodel.learn.logistic import Logistic
from costmodel.learn.splits import matched_on, split_runs, terrain_of
from costmodel.model.heading_features import FEATURES, feature_fields, pose_features
from costmodel.model.linear_head import MAX_COEFFICIENT, LinearHead
from costmodel.model.members import member_models
from costmodel.model.predictions import pose_predictions
from costmodel.model.stacked import HEADING_FREE, StackHead, network_score, stacked

PLATT = "platt"
# candidate → the features its logistic regression weighs beside z (None: the network's P)
CANDIDATES: dict[str, tuple[str, ...] | None] = {
    PLATT: None,
    "stack_roughness": ("roughness",),
    "stack": ("pitch_slope", "roll_slope", "roughness", "step_up", "step_down", "slope_ahead", "roughness_ahead"),
}


@dataclass(frozen=True)
class StackPoses:
    """One member's out-of-fold poses: its scores ``z``, the features ``[N, len(FEATURES)]``, the
    0/1 labels ``y`` and each pose's terrain (``terrain_of``)."""

    z: np.ndarray
    features: np.ndarray
    y: np.ndarray
    terrain: np.ndarray


def stack_poses(model, val_runs: Sequence[Run], footprint: tuple[float, float]) -> StackPoses:
    """``model``'s (one classifier network) :class:`StackPoses` at every labelled pose of
    ``val_runs`` its window scores, the features those of a robot of ``footprint`` (m)."""
    parts = []
    for run in runs_at_resolution([with_label(run) for run in val_runs], model.resolution):
        p = pose_predictions(model, run)
        y = run.cost(TRAVERSABLE)
        keep = np.isfinite(p) & np.isfinite(y)
        rows, cols = run.pose_cells()
        features = pose_features(feature_fields(run.map, footprint), rows[keep], cols[keep], run.trajectory.yaw[keep])
        parts.append((network_score(p[keep].astype(np.float64)), features, y[keep],
                      np.full(int(keep.sum()), terrain_of(run), dtype=object)))
    if not parts:
        return StackPoses(np.zeros(0), np.zeros((0, len(FEATURES))), np.zeros(0), np.zeros(0, dtype=object))
    return StackPoses(*(np.concatenate([part[k] for part in parts]) for k in range(4)))


class Predictor(Protocol):
    """A map fitted on poses: P(not traversable) of new poses' scores and features."""

    def predict(self, z: np.ndarray, features: np.ndarray) -> np.ndarray: ...


@dataclass(frozen=True)
class Fitted:
    """One candidate fitted on pooled poses: P of new poses, and its stack (None: ``platt``)."""

    name: str
    temperature: float = 1.0
    shift: float = 0.0
    logistic: Logistic | None = None

    def predict(self, z: np.ndarray, features: np.ndarray) -> np.ndarray:
        if self.logistic is None:
            return probability(z / self.temperature + self.shift)
        return self.logistic.predict(np.column_stack([z, features[:, _columns(self.name)]]))

    def head(self, footprint: tuple[float, float]) -> StackHead | None:
        """The stack of this fit on the unstandardised score and features (None for ``platt``, and
        for a fit a card cannot hold: an input of almost no spread, e.g. a near-constant network's
        score, unstandardised to a weight beyond ``linear_head.MAX_COEFFICIENT``)."""
        if self.logistic is None:
            return None
        weights, intercept = self.logistic.raw_weights()
        if not (np.isfinite(weights).all() and np.abs(np.append(weights, intercept)).max() <= MAX_COEFFICIENT):
            return None
        linear = np.zeros(len(FEATURES))
        linear[_columns(self.name)] = weights[1:]
        return StackHead(float(weights[0]), LinearHead(tuple(linear.tolist()), intercept, 0.0, footprint))


def _columns(name: str) -> list[int]:
    return [FEATURES.index(feature) for feature in CANDIDATES[name] or ()]


def fit(name: str, z: np.ndarray, features: np.ndarray, y: np.ndarray) -> Fitted:
    """Candidate ``name`` fitted on poses ``(z, features, y)`` (labels of both classes)."""
    if CANDIDATES[name] is None:
        return Fitted(name, *fit_calibration(z, y))
    return Fitted(name, logistic=Logistic(np.column_stack([z, features[:, _columns(name)]]), y))


def candidates_for(headings: int) -> list[str]:
    """The candidates of a network of ``headings`` bins: one bin weighs heading-free features only."""
    return [name for name, used in CANDIDATES.items()
            if headings > 1 or used is None or all(feature in HEADING_FREE for feature in used)]


def left_out_brier(parts: Sequence[StackPoses], names: Sequence[str],
                   fitter: Callable[[str, np.ndarray, np.ndarray, np.ndarray], Predictor] | None = None,
                   ) -> dict[str, float | None]:
    """Each candidate's Brier score over the poses of every validation terrain left out in turn
    (fitted on the others' poses by ``fitter(name, z, features, y)``, default :func:`fit`; module
    docstring); None without two terrains of both classes."""
    fitter = fitter or fit
    z, features, y, terrain = (np.concatenate([getattr(part, key) for part in parts])
                               for key in ("z", "features", "y", "terrain"))
    predicted: dict[str, list[np.ndarray]] = {name: [] for name in names}
    labels = []
    for held in sorted(set(terrain.tolist())):
        rest, at = terrain != held, terrain == held
        if np.unique(y[rest]).size < 2:
            continue
        for name in names:
            predicted[name].append(fitter(name, z[rest], features[rest], y[rest]).predict(z[at], features[at]))
        labels.append(y[at])
    if len(labels) < 2:
        return {name: None for name in names}
    truth = np.concatenate(labels)
    return {name: float(np.mean((np.concatenate(values) - truth) ** 2)) for name, values in predicted.items()}


def choose_stack(parts: Sequence[StackPoses], headings: int,
                 footprint: tuple[float, float]) -> tuple[StackHead | None, dict]:
    """The stack chosen on ``parts`` (module docstring), fitted on all their poses (None: ``platt``),
    and the record of the choice: each candidate's left-out Brier score, the chosen one, the
    pooled poses and terrains."""
    names = candidates_for(headings)
    brier = left_out_brier(parts, names)
    ranked = sorted(names, key=lambda name: (np.inf if brier[name] is None else brier[name], name != PLATT))
    if brier[PLATT] is None:
        ranked = [PLATT]
    heads = {}
    for name in ranked:     # the best that a card can hold (platt always)
        heads[name] = None if name == PLATT else fitted_head(name, parts, footprint)
        if name == PLATT or heads[name] is not None:
            chosen = name
            break
    record = {"rule": "leave one validation terrain out, lowest Brier score", "left_out_brier": brier,
              "chosen": chosen, "val_poses": int(sum(part.y.size for part in parts)),
              "val_terrains": len({t for part in parts for t in part.terrain.tolist()})}
    if chosen == PLATT:
        return None, record
    return heads[chosen], {**record, "features": list(CANDIDATES[chosen] or ())}


def fitted_head(name: str, parts: Sequence[StackPoses], footprint: tuple[float, float]) -> StackHead | None:
    """Stack candidate ``name`` (not ``platt``) fitted on all the poses of ``parts`` (None: one a
    card cannot hold, :meth:`Fitted.head`)."""
    z, features, y = (np.concatenate([getattr(part, key) for part in parts]) for key in ("z", "features", "y"))
    return fit(name, z, features, y).head(footprint)


def with_stack(model, runs: Sequence[Run], *, seed: int, footprint: tuple[float, float], options: dict | None = None,
               val_runs: Sequence[Run] | None = None):
    """A trained classifier (one network trained with ``seed``, or an ensemble, its members' seeds in
    its card) with the stack chosen on its members' validation runs — ``val_runs`` where the
    training was given them, else as each member's training drew them from ``runs``
    (``split_runs(runs, val_fraction, seed, …)`` with the training ``options``' ``val_fraction``
    and ``val_split``, the recipe's by default) — or as it is, the record of the choice in its
    card's ``training.calibration.stack``, where ``platt`` wins; ``footprint`` (m) the robot's,
    the features'."""
    from costmodel.learn.recipe import DEFAULT_RECIPE

    recipe = {**DEFAULT_RECIPE.options(), **(options or {})}
    val_fraction, val_split = recipe["val_fraction"], recipe["val_split"]
    card = model.card
    seeds = card["ensemble"]["seeds"] if "ensemble" in card else [seed]
    labelled = [with_label(run) for run in runs_at_resolution(list(runs), model.resolution)]   # as training splits them
    matched = matched_on(val_split, TRAVERSABLE)
    members = member_models(model)
    parts = [stack_poses(member, val_runs if val_runs else split_runs(labelled, val_fraction, member_seed, matched)[1],
                         footprint) for member, member_seed in zip(members, seeds)]
    head, record = choose_stack(parts, model.headings, footprint)
    if head is not None:
        return stacked(model, head, record)
    card["training"]["calibration"] = {**(card["training"].get("calibration") or {}), "stack": record}
    return type(model)(model.network, card)
