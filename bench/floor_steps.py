"""What scarab2's velocity cost depends on where it is dear (steps), and whether a map window can
see it: per pose of bench/floor_curve.py's runs, the simulator's own speed factor and its parts
where the leading legs step, from the true terrain and again from the robot's observed map.

    python bench/floor_steps.py --cache DIR [--val-start 4] [--runs 64] [--val 4]

``DIR`` is a bench/floor_curve.py ``--cache`` of scarab2 runs (the validation fold's truth in it).
For each pose the speed factor ``f`` of ``costmodel.sim.physics.TerrainResponse`` at the point
``front`` ahead along the pose's yaw is taken apart into its ground part (sinkage, vegetation,
relief), ``climb`` and ``traction``; ``instant = adjust(1 / f)`` is the cost a robot moving at that
factor through the whole velocity frame would measure (stuck: ``adjust(50)``). The same factor is
computed with the geometry (relief and gradients) from the *observed* elevation — what a map
window holds — and the true softness, vegetation and friction (which the window sees only through
colour). Records: per validation terrain, the correlation and RMSE of each against the truth
(all poses and poses whose truth is at least 5), and the poses where the relief ahead blocks the
robot; per training run with steps, the measured cost against the observed-map factor's cost by
band, so flights can be compared at the same physics; per validation terrain, how much of the
instant cost's dependence on the heading a Fourier series of each degree holds
(:func:`heading_series_record`). One JSON line each.

Reads the simulator's physics to analyse a cost; changes nothing of it.
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

import numpy as np
from scipy import ndimage

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from bench.floor_curve import SCORED_WINDOW, cached_run, training_terrain  # noqa: E402 - after the sys.path line above

ROBOT, COST = "scarab2", "velocity"
STALL_RAW = 50.0            # costmodel.core.costs' cap on v_cmd / v (1 / STUCK_FRACTION)
INSTANT_BANDS = ((1.0, 2.0), (2.0, 5.0), (5.0, 9.0), (9.0, 10.0))
HEADINGS = 64               # headings per pose for the Fourier-series check
HARMONICS = (0, 1, 2, 4, 8)


def factor_parts(response, x: np.ndarray, y: np.ndarray, yaw: np.ndarray) -> dict[str, np.ndarray]:
    """``TerrainResponse.factor_parts`` at each pose with the speed factor they make
    (``"factor"``: ``TerrainResponse.speed_factors``)."""
    return {**response.factor_parts(x, y, yaw), "factor": response.speed_factors(x, y, yaw)}


def observed_response(terrain, run):
    """The terrain's response with its ground replaced by the run's observed elevation (unknown
    cells: the true ground), so relief and gradients are the map window's."""
    from dataclasses import replace

    from costmodel.core.terrain_map import TerrainMap
    from costmodel.sim.bodies import get_body
    from costmodel.sim.physics import terrain_response

    observed = run.map.layer("elevation").astype(np.float64)
    observed = np.where(np.isfinite(observed), observed - terrain.vegetation, terrain.ground)
    layers = {name: terrain.map.layer(name) for name in terrain.map.channels}
    layers["elevation"] = observed.astype(np.float32)
    seen = replace(terrain, map=TerrainMap(layers, resolution=terrain.map.resolution, origin_x=terrain.map.origin_x,
                                           origin_y=terrain.map.origin_y, frame=terrain.map.frame))
    return terrain_response(seen, get_body(ROBOT))


def instant_cost(factor: np.ndarray) -> np.ndarray:
    """``adjust(v_cmd / v)`` of a robot moving at ``factor`` of its command (stuck: the cap)."""
    from costmodel.core.costs import adjust

    with np.errstate(divide="ignore"):
        return adjust(np.clip(1.0 / factor, 1.0, STALL_RAW))


def true_response(terrain):
    """scarab2's response to ``terrain`` itself (what the simulator drove on)."""
    from costmodel.sim.bodies import get_body
    from costmodel.sim.physics import terrain_response

    return terrain_response(terrain, get_body(ROBOT))


def pose_physics(terrain, response, run) -> dict[str, np.ndarray]:
    """Per pose of ``run`` (driven on ``terrain``, whose :func:`true_response` is ``response``): the
    factor's parts from the true terrain and the observed-map factor, with the relief (m) at the
    leading legs' cell and the largest within a cell of the pose's own."""
    from costmodel.sim.physics import relief_m

    body = response.body
    trajectory = run.trajectory
    x, y, yaw = (np.asarray(value, dtype=np.float64) for value in (trajectory.x, trajectory.y, trajectory.yaw))
    true = factor_parts(response, x, y, yaw)
    seen = factor_parts(observed_response(terrain, run), x, y, yaw)
    relief = relief_m(terrain.ground, terrain.map.resolution, body.leg_reach)
    h, w = relief.shape
    row, col = response.front_cells(x, y, yaw)
    under = ndimage.maximum_filter(relief, size=3, mode="nearest")
    rows, cols = run.pose_cells()
    return {**{f"true_{key}": value for key, value in true.items()},
            "seen_factor": seen["factor"], "relief_ahead": relief[row, col],
            "relief_under": under[np.clip(rows, 0, h - 1), np.clip(cols, 0, w - 1)],
            "steps": terrain.areas_at(row, col) == terrain.area_names.index("steps")}


def agreement(truth: np.ndarray, estimate: np.ndarray) -> dict:
    """Correlation and RMSE of ``estimate`` against ``truth``."""
    if truth.size < 3:
        return {"n": int(truth.size)}
    return {"n": int(truth.size), "corr": float(np.corrcoef(truth, estimate)[0, 1]),
            "rmse": float(np.sqrt(np.mean((truth - estimate) ** 2)))}


def validation_record(index: int, terrain, response, run, truth: np.ndarray) -> dict:
    """The truth against the instant costs of the true (``response``: :func:`true_response`) and
    the observed-map factors."""
    from costmodel.sim.truth import scored_poses

    keep = scored_poses(run, COST, SCORED_WINDOW)
    parts = {key: value[keep] for key, value in pose_physics(terrain, response, run).items()}
    t = truth[keep]
    dear = t >= 5.0
    true_cost, seen_cost = instant_cost(parts["true_factor"]), instant_cost(parts["seen_factor"])
    return {"scope": "validation", "terrain": index, "areas": run.area,
            "true_instant": agreement(t, true_cost), "seen_instant": agreement(t, seen_cost),
            "true_instant_dear": agreement(t[dear], true_cost[dear]),
            "seen_instant_dear": agreement(t[dear], seen_cost[dear]),
            "dear_poses": int(dear.sum()), "dear_on_steps": float(parts["steps"][dear].mean()) if dear.any() else None,
            "dear_mean": {key: float(parts[key][dear].mean()) for key in
                          ("true_ground", "true_climb", "true_traction", "true_factor", "relief_ahead",
                           "relief_under")} if dear.any() else None,
            "dear_blocked": float((parts["true_factor"][dear] == 0).mean()) if dear.any() else None,
            "corr_truth_relief_ahead": agreement(t, parts["relief_ahead"]).get("corr"),
            "corr_truth_relief_under": agreement(t, parts["relief_under"]).get("corr")}


def heading_series_record(index: int, terrain, response, run, truth: np.ndarray) -> dict:
    """How well a degree-M Fourier series in the heading can hold the true instant cost: per pose
    the log of ``v_cmd / v`` at :data:`HEADINGS` headings through the pose's cell centre, its
    least-squares series of each degree in :data:`HARMONICS`, read back at the pose's yaw and
    adjusted, against the instant cost there (RMSE, cost units; all poses and those whose truth
    is at least 5) — the best any ``terrex-fourier-v1`` head of that degree could do for this
    physics, whatever its trunk (``response``: :func:`true_response`)."""
    from costmodel.core.costs import adjust
    from costmodel.model.fourier import heading_basis
    from costmodel.sim.truth import scored_poses

    keep = scored_poses(run, COST, SCORED_WINDOW)
    rows, cols = run.pose_cells()
    res = terrain.map.resolution
    x, y = (cols[keep] + 0.5) * res, (rows[keep] + 0.5) * res
    yaw = np.asarray(run.trajectory.yaw, dtype=np.float64)[keep]
    theta = 2.0 * np.pi * np.arange(HEADINGS) / HEADINGS

    def log_raw(heading: np.ndarray) -> np.ndarray:
        factor = factor_parts(response, x, y, heading)["factor"]
        with np.errstate(divide="ignore"):
            return np.log(np.clip(1.0 / factor, 1.0, STALL_RAW))

    around = np.stack([log_raw(np.full_like(x, value)) for value in theta], axis=1)    # [N, K]
    own = adjust(np.exp(log_raw(yaw)))
    dear = truth[keep] >= 5.0
    record: dict = {"scope": "heading_series", "terrain": index, "areas": run.area, "n": int(keep.sum()),
                    "dear_poses": int(dear.sum()),
                    "instant_spread_over_headings": float(adjust(np.exp(around)).std(axis=1).mean())}
    for harmonics in HARMONICS:
        coefficients = np.linalg.lstsq(heading_basis(theta, harmonics), around.T, rcond=None)[0]   # [2M + 1, N]
        read = adjust(np.exp(np.sum(heading_basis(yaw, harmonics) * coefficients.T, axis=1)))
        error = read - own
        record[f"harmonics_{harmonics}"] = {
            "rmse": float(np.sqrt(np.mean(error ** 2))),
            "rmse_dear": float(np.sqrt(np.mean(error[dear] ** 2))) if dear.any() else None}
    return record


def training_record(index: int, run) -> dict | None:
    """Per band of the observed-map instant cost, the mean measured cost of a run with steps."""
    from costmodel.sim.truth import scored_poses

    if "steps" not in run.area.split(","):
        return None
    keep = scored_poses(run, COST, SCORED_WINDOW)
    terrain = training_terrain(index)
    parts = {key: value[keep] for key, value in pose_physics(terrain, true_response(terrain), run).items()}
    measured = run.cost(COST)[keep]
    seen_cost = instant_cost(parts["seen_factor"])
    bands = []
    for low, high in INSTANT_BANDS:
        inside = (seen_cost >= low) & (seen_cost < high) if high < 10 else seen_cost >= low
        bands.append({"band": [low, high], "n": int(inside.sum()),
                      "mean_measured": float(measured[inside].mean()) if inside.any() else None})
    return {"scope": "train", "terrain": index, "areas": run.area, "poses": int(keep.sum()),
            "seen_instant": agreement(measured, seen_cost), "bands": bands}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--cache", type=Path, required=True, help="bench/floor_curve.py's cache of scarab2 runs")
    parser.add_argument("--val-start", type=int, default=4, help="the validation fold's first run")
    parser.add_argument("--val", type=int, default=4, help="validation terrains")
    parser.add_argument("--runs", type=int, default=64, help="training runs")
    args = parser.parse_args()
    for i in range(args.val):
        index = args.val_start + i
        run, truth = cached_run(ROBOT, index, args.cache, truth_of=COST)
        terrain = training_terrain(index)
        response = true_response(terrain)           # once for both records
        print(json.dumps(validation_record(index, terrain, response, run, truth[COST])), flush=True)
        print(json.dumps(heading_series_record(index, terrain, response, run, truth[COST])), flush=True)
    for i in range(args.runs):
        index = args.val_start + args.val + i
        record = training_record(index, cached_run(ROBOT, index, args.cache)[0])
        if record is not None:
            print(json.dumps(record), flush=True)


if __name__ == "__main__":
    main()
