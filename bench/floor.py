"""The floor figures of bench/paths.py: per scored pose the squared errors of a model, the
constant, and the truth (binned, and at the pose's own yaw), and from them the RMSEs and the
gap to the floor, ``(model − floor) / (constant − floor)`` (0: as good as the truth, 1: the
constant)."""

from __future__ import annotations

import numpy as np


def squared_errors(model, constant: float, observed, run, truth: np.ndarray, pose_truths: dict) -> dict:
    """Per scored pose of ``run`` (``costmodel.sim.truth.scored_poses``) the squared error of
    the model (``model.score_cells`` on the ``observed`` map at the pose's cell and yaw), the
    constant, the binned truth ``truth`` [K, H, W] and the truth at the pose's yaw
    (``pose_truths``, ``costmodel.sim.truth.pose_truth``)."""
    from costmodel.sim import pose_values
    from costmodel.sim.truth import scored_poses

    method = model.cost_method
    keep = scored_poses(run, method, model.window)
    measured = run.cost(method)[keep]
    rows, cols = run.pose_cells()
    learned = model.score_cells(observed, rows[keep], cols[keep], yaw=run.trajectory.yaw[keep])
    return {key: (predicted - measured) ** 2 for key, predicted in (
        ("learned", learned), ("constant", constant), ("floor", pose_values(truth, run)[keep]),
        ("floor_pose", pose_truths[method][keep]))}


def gap_to_floor(rmse: float, floor: float, constant: float) -> float:
    """``(rmse − floor) / (constant − floor)``: 0 as good as the truth, 1 the constant."""
    return (rmse - floor) / (constant - floor)


def floor_entry(parts: dict) -> dict:
    """``rmse`` (learned, constant, floor, floor_pose) and ``floor_gap``, ``floor_gap_pose``
    from the squared errors of :func:`squared_errors` (lists of arrays per key)."""
    rmse = {key: float(np.sqrt(np.mean(np.concatenate(values)))) for key, values in parts.items()}
    return {"rmse": rmse, "floor_gap": gap_to_floor(rmse["learned"], rmse["floor"], rmse["constant"]),
            "floor_gap_pose": gap_to_floor(rmse["learned"], rmse["floor_pose"], rmse["constant"])}
