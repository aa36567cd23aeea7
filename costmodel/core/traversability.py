"""The traversability label of any run: did the robot get through where it was commanded to
move (Chavez-Garcia et al. 2018's rule, one rule for every robot and every run file)?

A pose is **not traversable** (label 1) when, commanded forward at it (``v_cmd > 0``), the
robot advanced less than ``d`` metres along its heading at the pose over the next ``T``
seconds; **traversable** (0) when it advanced at least ``d``; **unlabelled** (NaN) without a
forward command or without ``T`` seconds of run ahead. 1 is the bad outcome, like a high cost:
the label is what a classifier's P(not traversable) (``p_stuck``) predicts.

``d`` and ``T`` are per robot (:func:`label_rule`): the Pioneer 3-AT's are the paper's 0.10 m in
1.5 s; any other robot's default ``T`` is the same 1.5 s and ``d`` the same share of the distance
its command asks for, :data:`ADVANCE_SHARE` · v_cmd · T (the paper's 0.10 m of the 0.15 m/s ·
1.5 s = 0.225 m the Pioneer was commanded), so the rule scales with the robot's speed. A rule may
ask another share (``LabelRule.advance_share``). Round 8 measured a smaller one for Scarab II on
bench/paths.py's training runs only (docs/results.md "Round 8"): a share of 0.20 within 2.0 s marks
the simulator's stuck poses better (AUC 0.966 against ``stuck_mask`` at the poses, the default's
0.898), but classifiers trained on it rank the stuck cells of unseen training terrain far worse
(0.58 against 0.90) and fail more of the cross-fitted constrained plans (46 of 200 against 37), so
the default stays: the slowdowns the paper's share also marks are what a classifier learns the
stuck geometry from. The imported Pioneer runs carry the
paper's own labelling script's label instead (``costmodel.datasets.pioneer_labels``, same rule on
the CSV rows, with its exclusions).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from costmodel.core.run import Run, Trajectory

TRAVERSABLE = "traversable"
HORIZON_S = 1.5                  # T: the paper's look-ahead
ADVANCE_SHARE = 0.10 / (0.15 * HORIZON_S)   # d / (v_cmd · T) of the paper's Pioneer rule


@dataclass(frozen=True)
class LabelRule:
    """``advance_m`` d (None: ``advance_share`` of each pose's commanded distance
    v_cmd · T) within ``horizon_s`` T."""

    horizon_s: float = HORIZON_S
    advance_m: float | None = None
    advance_share: float = ADVANCE_SHARE


# robots whose d is fixed by a source: the Pioneer's paper
LABEL_RULES = {"pioneer3at": LabelRule(HORIZON_S, 0.10)}


def label_rule(robot: str) -> LabelRule:
    """The label rule of ``robot`` (built-in or custom): :data:`LABEL_RULES` or the speed-derived default."""
    return LABEL_RULES.get(robot, LabelRule())


def heading_advance(x: np.ndarray, y: np.ndarray, yaw: np.ndarray, x_ahead: np.ndarray,
                    y_ahead: np.ndarray) -> np.ndarray:
    """Displacement (m) from ``(x, y)`` to ``(x_ahead, y_ahead)`` projected on the heading ``yaw`` (rad)."""
    return (x_ahead - x) * np.cos(yaw) + (y_ahead - y) * np.sin(yaw)


def traversable_labels(trajectory: Trajectory, rule: LabelRule) -> np.ndarray:
    """The label of each pose (float ``[N]``: 1 not traversable, 0 traversable, NaN unlabelled;
    module docstring): the position ``T`` s ahead is interpolated between poses."""
    t = trajectory.t
    ahead = t + rule.horizon_s
    x_ahead = np.interp(ahead, t, trajectory.x)
    y_ahead = np.interp(ahead, t, trajectory.y)
    advance = heading_advance(trajectory.x, trajectory.y, trajectory.yaw, x_ahead, y_ahead)
    needed = (np.full(t.shape, rule.advance_m) if rule.advance_m is not None
              else rule.advance_share * trajectory.v_cmd * rule.horizon_s)
    labelled = (trajectory.v_cmd > 0) & (ahead <= t[-1])
    return np.where(labelled, (advance < needed).astype(np.float64), np.nan)


def with_label(run: Run) -> Run:
    """``run`` with its ``traversable`` label: the stored one, else computed from its
    trajectory by its robot's rule (run files written before the label existed)."""
    if TRAVERSABLE in run.costs:
        return run
    costs = {**run.costs, TRAVERSABLE: traversable_labels(run.trajectory, label_rule(run.robot))}
    return Run(robot=run.robot, area=run.area, source=run.source, map=run.map, trajectory=run.trajectory,
               costs=costs, c_max=run.c_max)
