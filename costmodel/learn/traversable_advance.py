"""Richer supervision for a traversability stack (issue 28, round 13): the advance the label
thresholds, not only the 0/1 label.

The Pioneer's label (``costmodel.datasets.pioneer_labels``) is 1 (not traversable) where the
robot advanced at most ``d`` = 0.10 m along its heading in the look-ahead. The advance itself says
more per pose: how far from the threshold the pose was. Two uses, both fitted on a stack's
out-of-fold validation poses (``costmodel.learn.stacking.StackPoses``: the score ``z`` and the
heading-aware features) and evaluated on the unchanged 0/1 label:

* :class:`AdvanceStack`: a ridge least-squares regression of the advance (clipped to
  ``[0, commanded]``: a backslide or a flip is "no advance", and an overshoot no more than the
  command) on ``[z, features]``; P(not traversable) = a logistic map of the predicted advance fitted
  on the label (the regression ranks, the map calibrates);
* :func:`margin_weights`: pose weights for the label's logistic stack that lower the poses whose
  advance lies within ``margin`` of ``d`` (the ambiguous ones) in training only;
* :func:`soft_labels`: a network's training target ``σ((d − advance) / s)`` in place of the 0/1
  label (the BCE loss takes targets in [0, 1]): a pose far below ``d`` near 1, far above near 0,
  one at the threshold 0.5 — the ambiguous poses pull the network less either way.
"""

from __future__ import annotations

import numpy as np

from costmodel.learn.logistic import L2, Logistic

PIONEER_COMMANDED_M = 0.225   # the Pioneer's command over the label's look-ahead: 0.15 m/s · 1.5 s


def margin_weights(advance: np.ndarray, threshold_m: float, margin_m: float) -> np.ndarray:
    """Each pose's training weight ``min(1, |advance − threshold| / margin)`` (advance and
    threshold in m): 0 at the threshold, 1 from ``margin_m`` away on."""
    if margin_m <= 0:
        raise ValueError(f"margin {margin_m} m: a positive margin expected")
    return np.minimum(1.0, np.abs(advance - threshold_m) / margin_m)


def soft_labels(advance: np.ndarray, threshold_m: float, scale_m: float) -> np.ndarray:
    """The soft label ``σ((threshold − advance) / scale)`` of each pose (advance, threshold and
    scale in m; NaN where the advance is): 1 is not traversable, as the 0/1 label."""
    if scale_m <= 0:
        raise ValueError(f"scale {scale_m} m: a positive scale expected")
    return 0.5 * (1.0 + np.tanh((threshold_m - advance) / (2.0 * scale_m)))


class AdvanceStack:
    """P(not traversable) from a linear regression of the advance (m) on ``[z, features]``
    (module docstring), fitted on poses of both labels."""

    def __init__(self, z: np.ndarray, features: np.ndarray, advance: np.ndarray, labels: np.ndarray,
                 commanded_m: float = PIONEER_COMMANDED_M) -> None:
        x = np.column_stack([z, features])
        self.mean, self.scale = x.mean(axis=0), x.std(axis=0) + 1e-12
        standard = (x - self.mean) / self.scale
        target = np.clip(advance, 0.0, commanded_m)
        self.offset = float(target.mean())
        # the ridge of the label's Logistic, on the same standardised inputs
        gram = standard.T @ standard / target.size + L2 * np.eye(standard.shape[1])
        self.coef = np.linalg.solve(gram, standard.T @ (target - self.offset) / target.size)
        self.link = Logistic(self.advance(z, features)[:, None], labels)

    def advance(self, z: np.ndarray, features: np.ndarray) -> np.ndarray:
        """The predicted (clipped) advance (m) of poses ``(z, features)``."""
        return ((np.column_stack([z, features]) - self.mean) / self.scale) @ self.coef + self.offset

    def predict(self, z: np.ndarray, features: np.ndarray) -> np.ndarray:
        """P(not traversable) of poses ``(z, features)``."""
        return self.link.predict(self.advance(z, features)[:, None])
