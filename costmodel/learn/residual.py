"""Training a ``terrex-residual-v1`` model (``costmodel.model.residual``): a heading-aware linear fit,
then a ``terrex-cnn-v1`` network trained on what it leaves.

1. The linear part ``w · f(pose, yaw) + b`` (``costmodel.model.linear_head``) is fitted by least
   squares on every pose of the **runs the training is given** (each pose at its own cell and
   yaw, poses with a finite positive cost) — before the recipe's validation split, so that every
   member of an ensemble (each with its own split) fits the same linear part; the 10 numbers it
   fits see the held-out terrains' poses, the network does not. ``level`` is those poses' mean cost.
2. Each pose's cost ``y`` becomes the shifted residual ``r = y − lin(pose) + level`` (kept at least
   1e-3: the network's output is a positive cost; a pose without a usable cost keeps it), and
   the recipe trains ``terrex-cnn-v1`` on it — its MSE on ``r`` is exactly the MSE of
   ``lin + net − level`` on ``y``, and its shrink fall-back pulls the network toward its constant
   ``level``, i.e. the model toward the linear fit.
3. The network's card becomes the residual model's (``architecture.linear`` added, K heading bins).
"""

from __future__ import annotations

import dataclasses
from collections.abc import Callable, Sequence

import numpy as np

from costmodel.core.errors import TerrexError
from costmodel.core.robots import RobotProfile
from costmodel.core.run import Run
from costmodel.learn.cards import run_digest
from costmodel.model.cost_model import CostModel
from costmodel.model.linear_head import MAX_COEFFICIENT, RESIDUAL_ID, LinearHead
from costmodel.model.network import ARCHITECTURE_ID
from costmodel.model.oriented import DEFAULT_HEADINGS
from costmodel.model.residual import ResidualModel, residual_card

MIN_RESIDUAL = 1e-3   # the shifted residual's floor (the network predicts a positive cost)


def pose_linear_features(run: Run, head_footprint: tuple[float, float]) -> tuple[np.ndarray, np.ndarray]:
    """``(features [N, F], on_map [N])`` of every pose of ``run`` at its cell and yaw (poses off the
    map: zeros, ``on_map`` False)."""
    from costmodel.model.heading_features import FEATURES, feature_fields, pose_features

    rows, cols = run.pose_cells()
    height, width = run.map.shape
    on_map = (rows >= 0) & (rows < height) & (cols >= 0) & (cols < width)
    features = np.zeros((rows.size, len(FEATURES)))
    if on_map.any():
        features[on_map] = pose_features(feature_fields(run.map, head_footprint), rows[on_map], cols[on_map],
                                         run.trajectory.yaw[on_map])
    return features, on_map


def fit_linear_head(runs: Sequence[Run], cost: str, footprint: tuple[float, float],
                    features: Sequence[tuple[np.ndarray, np.ndarray]] | None = None) -> LinearHead:
    """The linear part fitted on the poses of ``runs`` with a finite positive ``cost``
    (``features``: each run's :func:`pose_linear_features`, when the caller has them already)."""
    if features is None:
        features = [pose_linear_features(run, footprint) for run in runs]
    parts = [(pair, run.cost(cost)) for pair, run in zip(features, runs)]
    on_poses = np.concatenate([f[on_map] for (f, on_map), _ in parts])
    costs = np.concatenate([y[on_map] for (_, on_map), y in parts])
    keep = np.isfinite(costs) & (costs > 0) & np.isfinite(on_poses).all(axis=1)
    if keep.sum() < 2:
        raise TerrexError(f"{RESIDUAL_ID}: no usable poses to fit the linear part on")
    with np.errstate(all="ignore"):
        head = LinearHead.fit(on_poses[keep], costs[keep], footprint)
    values = np.array([*head.weights, head.intercept, head.level])
    if not (np.isfinite(values).all() and (np.abs(values) <= MAX_COEFFICIENT).all()):
        raise TerrexError(f"{RESIDUAL_ID}: the linear part fitted on these runs is not finite or exceeds "
                          f"±{MAX_COEFFICIENT:g} (check the maps' elevations)")
    return head


def shifted_run(run: Run, cost: str, head: LinearHead,
                features: tuple[np.ndarray, np.ndarray] | None = None) -> Run:
    """``run`` with its ``cost`` replaced by the shifted residual (module docstring); ``features``:
    its :func:`pose_linear_features`, when the caller has them already."""
    values, on_map = features if features is not None else pose_linear_features(run, head.footprint)
    y = run.cost(cost)
    linear = np.where(on_map, values @ np.asarray(head.weights) + head.intercept, head.level)
    usable = np.isfinite(y) & (y > 0)
    residual = np.where(usable, np.maximum(y - linear + head.level, MIN_RESIDUAL), y)
    return dataclasses.replace(run, costs={**run.costs, cost: residual.astype(y.dtype)})


def train_residual(runs: list[Run], val_runs: list[Run] | None, *, profile: RobotProfile, cost: str,
                   train_network, **kwargs) -> ResidualModel:
    """A ``terrex-residual-v1`` model of ``profile``'s robot for ``cost`` (module docstring):
    ``train_network(runs, val_runs=..., architecture_id="terrex-cnn-v1", **kwargs)`` trains the
    network on the shifted runs (``costmodel.learn.training.train``)."""
    return over_linear_fit(runs, val_runs, cost=cost, footprint=profile.footprint,
                           train_network=lambda shifted, shifted_val: train_network(
                               shifted, val_runs=shifted_val, cost=cost, architecture_id=ARCHITECTURE_ID, **kwargs))


def over_linear_fit(runs: list[Run], val_runs: list[Run] | None, *, cost: str, footprint: tuple[float, float],
                    train_network: Callable[[list[Run], list[Run] | None], CostModel]) -> ResidualModel:
    """The linear part fitted on ``runs`` (a robot of ``footprint`` metres, ``cost``), and
    ``train_network(shifted runs, shifted validation runs)`` — a direct training or a transfer
    (``costmodel.learn.transfer``) of a ``terrex-cnn-v1`` network — made the residual model over it;
    its card's datasets are the runs as given."""
    features = [pose_linear_features(run, footprint) for run in runs]   # once: the fit and the shift read them
    head = fit_linear_head(runs, cost, footprint, features)
    shifted = [shifted_run(run, cost, head, pair) for run, pair in zip(runs, features)]
    shifted_val = [shifted_run(run, cost, head) for run in val_runs] if val_runs else val_runs
    model = train_network(shifted, shifted_val)
    card = model.card
    # the datasets are the runs as given (their digests), not their shifted copies
    original = {run_digest(copy): run_digest(run)
                for copy, run in zip([*shifted, *(shifted_val or [])], [*runs, *(val_runs or [])])}
    card["datasets"] = [{**entry, "sha256": original.get(entry["sha256"], entry["sha256"])}
                        for entry in card["datasets"]]
    card["training"] = {**card["training"], "linear": {"fitted_on": "the training runs as given, before the "
                                                       "validation split", "runs": len(runs)}}
    return ResidualModel(model.network, residual_card(card, head, DEFAULT_HEADINGS))
