"""Logistic regression by maximum likelihood with a small ridge: the label's baselines of the
generalization protocol (``costmodel.experiments.generalization_classify``) and the traversability
classifier's stack (``costmodel.learn.stacking``)."""

from __future__ import annotations

import numpy as np
from scipy import optimize

L2 = 1e-3   # a small ridge on the logistic weights (standardised features): separable folds stay finite


class Logistic:
    """``P = σ(w · (f − μ) / s + b)`` by maximum likelihood (L-BFGS) on training poses, each pose's
    log-likelihood weighed by ``weights`` (≥ 0, not all 0; None: every pose 1)."""

    def __init__(self, features: np.ndarray, labels: np.ndarray, weights: np.ndarray | None = None) -> None:
        self.mean, self.scale = features.mean(axis=0), features.std(axis=0) + 1e-12
        x = np.column_stack([(features - self.mean) / self.scale, np.ones(features.shape[0])])
        # unweighted: the plain mean, as before (the product's stacks reproduce to the last digit)
        share = None if weights is None else weights / np.sum(weights)

        def loss(w: np.ndarray) -> tuple[float, np.ndarray]:
            z = x @ w
            pose_loss, residual = np.logaddexp(0.0, z) - labels * z, 1.0 / (1.0 + np.exp(-z)) - labels
            if share is None:
                value, grad = np.mean(pose_loss), x.T @ residual / labels.size
            else:
                value, grad = np.sum(share * pose_loss), x.T @ (share * residual)
            value += L2 * np.sum(w[:-1] ** 2)
            grad[:-1] += 2 * L2 * w[:-1]
            return float(value), grad

        self.coef = optimize.minimize(loss, np.zeros(x.shape[1]), jac=True, method="L-BFGS-B").x

    def predict(self, features: np.ndarray) -> np.ndarray:
        z = ((features - self.mean) / self.scale) @ self.coef[:-1] + self.coef[-1]
        return 1.0 / (1.0 + np.exp(-z))

    def raw_weights(self) -> tuple[np.ndarray, float]:
        """``(w, b)`` of the same P on the unstandardised features: ``σ(w · f + b)``."""
        weights = self.coef[:-1] / self.scale
        return weights, float(self.coef[-1] - np.dot(weights, self.mean))
