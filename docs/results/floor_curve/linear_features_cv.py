"""Issue 23, round 8 (not product code): would the residual's linear part gain from features the
turned-rectangle fits know? Two-fold cross-validation of the linear fit alone on Spot's angle
cost, on bench/floor_curve.py's **training runs 4-11 only** (fold A: runs 4-7 fitted, 8-11
scored; fold B the reverse; pooled RMSE) — never its validation runs 0-3, never bench/paths.py's
test terrains 1401-1406.

    OMP_NUM_THREADS=1 python docs/results/floor_curve/linear_features_cv.py

Candidates on top of the nine one-pass features (``costmodel.model.heading_features``), each
read as the product would read it (bilinear on edge-padded map-frame fields, at offsets turned
by the pose's yaw): ``corner_pitch`` / ``corner_roll``, the plane through the four corner reads
of the level field (|FL + FR − RL − RR| / 2·length, |FL − FR + RL − RR| / 2·width: the turned
footprint's tilt, no read the product does not make already); ``rect_pitch`` / ``rect_roll``,
the rotated footprint's least-squares slope from the strip (level) field at one-cell steps along
(across) the heading — what Σ s·z over the turned rectangle is, read as a line of box sums;
``step_fine:B``, step up / down from a B-cell box at the strip's points and both its edges (the
baseline's max over the whole strip, sharper than the nine's strip mean); ``squares``,
``products``: quadratic terms of the nine. One JSON line per feature set.
"""
import json
import sys
from pathlib import Path

import numpy as np
from scipy import ndimage

sys.path.insert(0, str(Path(__file__).resolve().parents[3]))   # the repository root
from bench import floor_curve as fc
from costmodel.core.robots import get_robot
from costmodel.experiments.geometric import LinearGeometric
from costmodel.experiments.geometric import pose_features as baseline_features
from costmodel.model import heading_features as hf

LENGTH, WIDTH = get_robot("spot").footprint
RUNS = [fc.terrain_run("spot", 4 + i)[1] for i in range(8)]
_NINE: dict[int, tuple] = {}


def nine(run):
    """``(fields, rows, cols, yaw, [N, 9] features)`` of ``run``'s poses."""
    if id(run) not in _NINE:
        fields = hf.feature_fields(run.map, (LENGTH, WIDTH))
        rows, cols = run.pose_cells()
        _NINE[id(run)] = (fields, rows, cols, run.trajectory.yaw,
                          hf.pose_features(fields, rows, cols, run.trajectory.yaw))
    return _NINE[id(run)]


def with_extras(run, names):
    fields, rows, cols, yaw, base = nine(run)
    m, res = fields.margin, run.map.resolution
    padded = fields.padded.astype(np.float64)
    u, v = np.stack([np.cos(yaw), np.sin(yaw)]), np.stack([-np.sin(yaw), np.cos(yaw)])
    a, b = LENGTH / 2 / res, WIDTH / 2 / res

    def at(field, along, left):
        return ndimage.map_coordinates(field, [rows + m + along * u[1] + left * v[1],
                                               cols + m + along * u[0] + left * v[0]], order=1, mode="nearest")

    fl, fr, rl, rr = at(padded[3], a, b), at(padded[3], a, -b), at(padded[3], -a, b), at(padded[3], -a, -b)
    out = [base]
    for name in names:
        if name == "corner_pitch":
            out.append(np.abs(fl + fr - rl - rr) / (4 * a * res))
        elif name == "corner_roll":
            out.append(np.abs(fl - fr + rl - rr) / (4 * b * res))
        elif name in ("rect_pitch", "rect_roll"):
            half = a if name == "rect_pitch" else b
            steps = np.arange(-half, half + 1e-9, 1.0)
            steps -= steps.mean()
            line = [at(padded[4], s, 0.0) if name == "rect_pitch" else at(padded[3], 0.0, s) for s in steps]
            out.append(np.abs(sum(s * z for s, z in zip(steps, line)) / np.sum(steps ** 2)) / res)
        elif name.startswith("step_fine:"):
            box = int(name.split(":")[1])
            z = hf.filled_elevation(run.map)
            z = np.pad(ndimage.uniform_filter(z - z.mean(), box, mode="nearest") if box > 1 else z - z.mean(), m,
                       mode="edge")
            reads = np.stack([at(z, d, lateral) for d in fields.ahead for lateral in (-b, 0.0, b)])
            level = padded[3][rows + m, cols + m]
            out += [reads.max(axis=0) - level, level - reads.min(axis=0)]
        elif name == "squares":
            out.append(base ** 2)
        elif name == "products":
            out += [base[:, i] * base[:, j] for i in range(9) for j in range(i, 9)]
        else:
            raise KeyError(name)
    return np.column_stack(out)


def two_fold_rmse(featurize) -> float:
    squared, count = 0.0, 0
    for fit, scored in ((RUNS[:4], RUNS[4:]), (RUNS[4:], RUNS[:4])):
        x = np.concatenate([featurize(run) for run in fit])
        y = np.concatenate([run.cost("angle") for run in fit])
        keep = np.isfinite(y) & (y > 0) & np.isfinite(x).all(axis=1)
        linear = LinearGeometric(x[keep], y[keep])
        xs = np.concatenate([featurize(run) for run in scored])
        ys = np.concatenate([run.cost("angle") for run in scored])
        keep = np.isfinite(ys) & (ys > 0)
        squared += float(np.sum((linear.predict(xs[keep]) - ys[keep]) ** 2))
        count += int(keep.sum())
    return round(float(np.sqrt(squared / count)), 5)


SETS = [[], ["corner_pitch", "corner_roll"], ["rect_pitch"], ["rect_roll"], ["rect_pitch", "rect_roll"],
        ["step_fine:1"], ["step_fine:3"], ["step_fine:5"], ["corner_pitch", "corner_roll", "step_fine:3"],
        ["corner_pitch", "rect_roll", "step_fine:3"], ["squares"], ["products"]]
print(json.dumps({"features": "the linear baseline's seven (turned rectangles)",
                  "rmse_two_fold": two_fold_rmse(baseline_features)}), flush=True)
for names in SETS:
    print(json.dumps({"features": ["nine", *names], "rmse_two_fold": two_fold_rmse(lambda r, names=names: with_extras(r, names))}),
          flush=True)
