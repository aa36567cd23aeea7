"""Training a ``terrex-residual-v1`` model (``costmodel.model.residual``): a heading-aware linear fit,
then a ``terrex-cnn-v1`` network trained on what it leaves.

1. The linear part ``w · f(pose, yaw) + b`` (``costmodel.model.linear_head``) is fitted by ridge
   least squares on every pose of the **runs the training is given** (each pose at its own cell
   and yaw, poses with a finite positive cost) — before the recipe's validation split, so that
   every member of an ensemble (each with its own split) fits the same linear part; the 10
   numbers it fits see the held-out terrains' poses, the network does not. The ridge penalty
   (:data:`PENALTIES`, from least squares to the constant) is chosen by leave-one-group-out
   cross-validation on those poses, grouped by terrain (else run, else stretch of the one run),
   so that few runs give a fit that does not extrapolate. ``level`` is those poses' mean cost.
2. Each pose's cost ``y`` becomes the shifted residual ``r = y − lin(pose) + level`` (kept at least
   1e-3: the network's output is a positive cost; a pose without a usable cost keeps it), and
   the recipe trains ``terrex-cnn-v1`` on it — its MSE on ``r`` is exactly the MSE of
   ``lin + net − level`` on ``y``, and its shrink fall-back pulls the network toward its constant
   ``level``, i.e. the model toward the linear fit.
3. The network's card becomes the residual model's (``architecture.linear`` added, K heading bins).
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass

import numpy as np

from costmodel.core.errors import NoTrainingSamples, TerrexError
from costmodel.core.robots import RobotProfile
from costmodel.core.run import Run
from costmodel.learn.cards import run_digest
from costmodel.learn.splits import terrain_of
from costmodel.model.cost_model import CostModel
from costmodel.model.linear_head import MAX_COEFFICIENT, RESIDUAL_ID, LinearHead
from costmodel.model.network import ARCHITECTURE_ID
from costmodel.model.oriented import DEFAULT_HEADINGS
from costmodel.model.residual import ResidualModel, residual_card

MIN_RESIDUAL = 1e-3   # the shifted residual's floor (the network predicts a positive cost)
# The linear part's ridge penalties, per pose on standardized features (LinearHead.fit): 0 is least
# squares, inf the constant. A fit on few runs extrapolates to other terrain (Table 3's quick
# Scarab II velocity on one run: 5.1 against the constant's 2.3 on the test runs); the penalty is
# chosen by cross-validation on the runs it is fitted on (docs/model.md, "The residual regressor").
PENALTIES = (0.0, 0.01, 0.03, 0.1, 0.3, 1.0, 3.0, 10.0, 30.0, 100.0, math.inf)
CV_CHUNKS = 5         # cross-validation groups of the poses of a single run (or of runs of one terrain and one run)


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


def cv_groups(runs: Sequence[Run], poses: Sequence[int]) -> np.ndarray:
    """The cross-validation group of each usable pose (``poses``: how many each run has, in
    order): its run's terrain (``costmodel.learn.splits.terrain_of``) when the runs drove two or
    more, else its run when there are two or more, else one of :data:`CV_CHUNKS` contiguous
    stretches of the poses."""
    terrains = [terrain_of(run) for run in runs]
    keys = terrains if len(set(terrains)) >= 2 else list(range(len(runs)))
    if len(set(keys)) >= 2:
        ids = {key: index for index, key in enumerate(dict.fromkeys(keys))}
        return np.repeat([ids[key] for key in keys], poses)
    return np.arange(sum(poses)) * CV_CHUNKS // max(1, sum(poses))


@dataclass(frozen=True)
class Moments:
    """Sums over poses that a ridge fit and its held-out error need: count, Σf, Σffᵀ, Σy, Σfy, Σy²
    (float64; ``f`` the features, ``y`` the costs), so cross-validation reads the poses once."""

    n: float
    f: np.ndarray
    ff: np.ndarray
    y: float
    fy: np.ndarray
    yy: float

    @classmethod
    def of(cls, features: np.ndarray, costs: np.ndarray) -> Moments:
        f, y = features.astype(np.float64), costs.astype(np.float64)
        return cls(float(y.size), f.sum(axis=0), f.T @ f, float(y.sum()), f.T @ y, float(y @ y))

    def __add__(self, other: Moments) -> Moments:
        return Moments(*(a + b for a, b in zip(dataclasses.astuple(self), dataclasses.astuple(other))))

    def __sub__(self, other: Moments) -> Moments:
        return Moments(*(a - b for a, b in zip(dataclasses.astuple(self), dataclasses.astuple(other))))

    def ridge(self, penalty: float) -> tuple[np.ndarray, float]:
        """``(weights, intercept)`` minimising the squared error plus ``penalty · n · |w_std|²``, the
        weights of the standardized features (0: least squares, the minimum-norm one when features
        are collinear; ``inf``: every weight 0, the mean)."""
        mean_y = self.y / self.n
        if math.isinf(penalty):
            return np.zeros(self.f.size), mean_y
        mean = self.f / self.n
        covariance = self.ff / self.n - np.outer(mean, mean)
        variance = np.diag(covariance)
        # a feature constant over the poses (to rounding) keeps a zero weight
        varies = variance > 1e-10 * np.maximum(mean ** 2, 1e-12)
        spread = np.sqrt(variance[varies])
        gram = covariance[np.ix_(varies, varies)] / np.outer(spread, spread) + penalty * np.eye(spread.size)
        cross = (self.fy / self.n - mean * mean_y)[varies] / spread
        weights = np.zeros(self.f.size)
        weights[varies] = np.linalg.lstsq(gram, cross, rcond=None)[0] / spread
        return weights, float(mean_y - mean @ weights)

    def squared_error(self, weights: np.ndarray, intercept: float) -> float:
        """Σ (w · f + b − y)² over the poses summed."""
        return float(weights @ self.ff @ weights + 2 * intercept * (weights @ self.f) + self.n * intercept ** 2
                     - 2 * (weights @ self.fy) - 2 * intercept * self.y + self.yy)


def choose_penalty(features: np.ndarray, costs: np.ndarray, groups: np.ndarray) -> tuple[float, dict[str, float]]:
    """``(penalty, RMSE by penalty)``: the ridge penalty of :data:`PENALTIES` whose fit, refitted
    without each group in turn, predicts the held-out group's poses with the lowest RMSE over all
    of them pooled (ties: the larger penalty, the simpler fit)."""
    parts = [Moments.of(features[groups == group], costs[groups == group]) for group in np.unique(groups)]
    total = sum(parts[1:], parts[0])
    scores = {f"{penalty:g}": math.sqrt(max(0.0, sum(part.squared_error(*(total - part).ridge(penalty))
                                                     for part in parts)) / costs.size)
              for penalty in PENALTIES}
    best = min(PENALTIES, key=lambda penalty: (round(scores[f"{penalty:g}"], 12), -penalty))
    return best, scores


def fit_linear_head(runs: Sequence[Run], cost: str, footprint: tuple[float, float],
                    features: Sequence[tuple[np.ndarray, np.ndarray]] | None = None) -> LinearHead:
    """The linear part fitted on the poses of ``runs`` with a finite positive ``cost``
    (``features``: each run's :func:`pose_linear_features`, when the caller has them already),
    its ridge penalty chosen by cross-validation on those poses (:func:`choose_penalty` over
    :func:`cv_groups`; :func:`linear_fit` says which and why)."""
    return linear_fit(runs, cost, footprint, features)[0]


def linear_fit(runs: Sequence[Run], cost: str, footprint: tuple[float, float],
               features: Sequence[tuple[np.ndarray, np.ndarray]] | None = None) -> tuple[LinearHead, dict]:
    """:func:`fit_linear_head` and the card's record of its penalty's choice
    (``{"penalty", "chosen_by", "cv_rmse"}``)."""
    if features is None:
        features = [pose_linear_features(run, footprint) for run in runs]
    kept = []
    for (f, on_map), run in zip(features, runs):
        y = run.cost(cost)
        usable = on_map & np.isfinite(y) & (y > 0) & np.isfinite(f).all(axis=1)
        kept.append((f[usable], y[usable]))
    on_poses = np.concatenate([f for f, _ in kept])
    costs = np.concatenate([y for _, y in kept])
    if costs.size < 2:
        raise NoTrainingSamples(f"{RESIDUAL_ID}: no usable poses to fit the linear part on")
    groups = cv_groups(runs, [y.size for _, y in kept])
    penalty, scores = choose_penalty(on_poses, costs, groups) if np.unique(groups).size >= 2 else (0.0, {})
    with np.errstate(all="ignore"):
        weights, intercept = Moments.of(on_poses, costs).ridge(penalty)
    head = LinearHead(tuple(float(v) for v in weights), intercept, float(costs.mean()),
                      (float(footprint[0]), float(footprint[1])))
    values = np.array([*head.weights, head.intercept, head.level])
    if not (np.isfinite(values).all() and (np.abs(values) <= MAX_COEFFICIENT).all()):
        raise TerrexError(f"{RESIDUAL_ID}: the linear part fitted on these runs is not finite or exceeds "
                          f"±{MAX_COEFFICIENT:g} (check the maps' elevations)")
    how = (f"leave-one-group-out cross-validation over {np.unique(groups).size} groups of the poses it is "
           "fitted on (their runs' terrains, else runs, else contiguous stretches)" if scores else
           "one group of poses only: least squares")
    return head, {"penalty": f"{penalty:g}", "chosen_by": how, "cv_rmse": scores}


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
    head, penalty = linear_fit(runs, cost, footprint, features)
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
                                                       "validation split", "runs": len(runs), **penalty}}
    return ResidualModel(model.network, residual_card(card, head, DEFAULT_HEADINGS))
