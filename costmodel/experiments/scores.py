"""Scores of per-pose predictions on held-out terrain: RMSE, ratio to the constant, Spearman
correlation, the AUC against a binary label, and the coverage of ±kσ intervals."""

from __future__ import annotations

import numpy as np
from scipy import stats

from costmodel.learn.metrics import auc, rmse


def spearman(predicted: np.ndarray, measured: np.ndarray) -> float | None:
    """Spearman's rank correlation (ties get their mean rank); None when either is constant."""
    if np.ptp(predicted) == 0 or np.ptp(measured) == 0:
        return None
    return float(stats.spearmanr(predicted, measured).statistic)


def predictor_scores(predicted: np.ndarray, measured: np.ndarray, constant_rmse: float,
                     label: np.ndarray | None = None) -> dict:
    """``{"rmse", "ratio_to_constant", "spearman"}`` (and ``"auc"`` of ``-predicted`` — a low
    cost predicting the label's "traversable" — when ``label`` is given)."""
    error = rmse(predicted, measured)
    out = {"rmse": error, "ratio_to_constant": error / constant_rmse if constant_rmse > 0 else None,
           "spearman": spearman(predicted, measured)}
    if label is not None:
        out["auc"] = auc(-np.asarray(predicted, np.float64), label)
    return out


def coverage(predicted: np.ndarray, sigma: np.ndarray, measured: np.ndarray, k: float = 2.0) -> float:
    """Share of poses whose measured cost lies within ``predicted ± k·sigma``."""
    return float(np.mean(np.abs(measured - predicted) <= k * sigma))
