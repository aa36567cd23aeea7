"""The answer to a plan request, given its costmaps: ``planner.plan_world`` on each, as the
API's JSON (or, with ``format``, a nav_msgs/Path). Lean on imports (planner, the schemas) so
that an OMPL worker process, which runs :func:`answer_from_files`, starts quickly.
"""

from __future__ import annotations

import json
import math
from dataclasses import dataclass

import numpy as np

from app.service.schemas import MultiPlanOut, PlanIn, PlanOut
from app.store.costmaps import layer_shape
from costmodel.io.npyfile import read_stored_npy

PLAN_OPTIONS = ("method", "objective", "connectivity", "corner_cutting", "unknown_cost", "lethal", "time_limit",
                "seed")


@dataclass(frozen=True)
class Target:
    """One costmap to plan on: its description, where its values are (``[H, W]``, or with
    ``oriented`` the ``[K, H, W]`` heading bins), where its σ is when the plan has a risk, and
    the robot the answer names (None: the costmap's)."""

    costmap: dict
    path: str
    sigma_path: str | None
    robot: str | None
    oriented: bool = False

    @property
    def shape(self) -> tuple[int, ...]:
        """The shape of the arrays at ``path`` and ``sigma_path``, as the costmap's record says."""
        return layer_shape(self.costmap["shape"], self.costmap["headings"], self.oriented)


@dataclass(frozen=True)
class Loaded:
    """A target with its values in memory."""

    target: Target
    costs: np.ndarray
    sigma: np.ndarray | None


def plan_on(costmap: dict, costs: np.ndarray, sigma: np.ndarray | None, body: PlanIn):
    """One plan on one costmap: (the answer's dict, the ``planner.WorldPath``)."""
    from planner import GridGeometry, plan_world

    geometry = GridGeometry(costmap["resolution"], *costmap["origin"], frame=costmap["frame"])
    options = {key: getattr(body, key) for key in PLAN_OPTIONS if getattr(body, key) is not None}
    world = plan_world(costs, geometry, (body.start.x, body.start.y), (body.goal.x, body.goal.y),
                       sigma=sigma, risk=body.risk, **options)
    path = world.path
    found = bool(world.found)
    return {"robot": costmap.get("robot"), "model": costmap["model"], "costmap_id": costmap["id"],
            "map_id": costmap["map_id"], "headings": int(costs.shape[0]) if costs.ndim == 3 else 1,
            "risk": body.risk, "found": found, "message": path.message,
            "path": world.to_dict(), "cost": float(world.cost) if found and math.isfinite(world.cost) else None,
            "costs": [c if math.isfinite(c) else None for c in world.costs.tolist()],
            "cells": np.asarray(path.cells).tolist(),
            "stats": {"expanded": int(path.expanded), "seconds": float(path.seconds), "method": path.method,
                      "objective": path.objective, "poses": len(world.xy), "length_m": world.length_m}}, world


def answer(body: PlanIn, loaded: list[Loaded], fmt: str | None = None) -> bytes:
    """The JSON answer: one plan (PlanOut), or one per robot (MultiPlanOut) for ``robots``;
    with ``fmt`` (``costmodel.io.ros_outputs.PATH_FORMATS``) the one plan's path as a ``nav_msgs/Path`` (ROS 2 or
    ROS 1 field names; headings from the path's direction; no poses when no path was found)."""
    from costmodel.io import ros_outputs

    plans = []
    for item in loaded:
        plan, world = plan_on(item.target.costmap, item.costs, item.sigma, body)
        plans.append({**plan, "robot": item.target.robot or plan["robot"]})
    if fmt is not None:
        message = ros_outputs.path_message(world.xy, world.yaw, item.target.costmap["frame"],
                                           ros=1 if fmt == "path_ros1" else 2)
        return json.dumps(message, separators=(",", ":")).encode()
    if body.robots is not None:
        return MultiPlanOut.model_validate({"plans": plans}).model_dump_json().encode()
    return PlanOut.model_validate(plans[0]).model_dump_json().encode()


def answer_from_files(body_json: str, targets: list[Target], fmt: str | None = None) -> bytes:
    """:func:`answer` with each costmap read from its store files (in an OMPL worker process;
    a costmap deleted meanwhile raises FileNotFoundError)."""
    loaded = [Loaded(target, read_stored_npy(target.path, target.shape),
                     None if target.sigma_path is None else read_stored_npy(target.sigma_path, target.shape))
              for target in targets]
    return answer(PlanIn.model_validate_json(body_json), loaded, fmt)
