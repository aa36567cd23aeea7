"""The answer to a plan request, given its costmaps: ``planner.plan_world`` on each, as the
API's JSON. Lean on imports (planner, the schemas) so that an OMPL worker process, which
runs :func:`answer_from_files`, starts quickly.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from app.service.schemas import MultiPlanOut, PlanIn, PlanOut

PLAN_OPTIONS = ("method", "objective", "connectivity", "corner_cutting", "unknown_cost", "lethal", "time_limit",
                "seed")


@dataclass(frozen=True)
class Target:
    """One costmap to plan on: its description, where its values are, and the robot the
    answer names (None: the costmap's)."""

    costmap: dict
    path: str
    robot: str | None


def plan_on(costmap: dict, costs: np.ndarray, body: PlanIn) -> dict:
    """One plan on one costmap, as the API returns it."""
    from planner import GridGeometry, plan_world

    geometry = GridGeometry(costmap["resolution"], costmap["origin"][0], costmap["origin"][1], costmap["frame"])
    options = {key: getattr(body, key) for key in PLAN_OPTIONS if getattr(body, key) is not None}
    world = plan_world(costs, geometry, (body.start.x, body.start.y), (body.goal.x, body.goal.y), **options)
    path = world.path
    found = bool(world.found)
    return {"robot": costmap.get("robot"), "model": costmap["model"], "costmap_id": costmap["id"],
            "map_id": costmap["map_id"], "found": found, "message": path.message,
            "path": world.to_dict(), "cost": float(world.cost) if found and math.isfinite(world.cost) else None,
            "costs": [c if math.isfinite(c) else None for c in world.costs.tolist()],
            "cells": np.asarray(path.cells).tolist(),
            "stats": {"expanded": int(path.expanded), "seconds": float(path.seconds), "method": path.method,
                      "objective": path.objective, "poses": len(world.xy), "length_m": world.length_m}}


def answer(body: PlanIn, targets: list[tuple[Target, np.ndarray]]) -> bytes:
    """The JSON answer: one plan (PlanOut), or one per robot (MultiPlanOut) for ``robots``."""
    plans = []
    for target, costs in targets:
        plan = plan_on(target.costmap, costs, body)
        plans.append({**plan, "robot": target.robot or plan["robot"]})
    if body.robots is not None:
        return MultiPlanOut.model_validate({"plans": plans}).model_dump_json().encode()
    return PlanOut.model_validate(plans[0]).model_dump_json().encode()


def answer_from_files(body_json: str, targets: list[Target]) -> bytes:
    """:func:`answer` with each costmap read from its store file (in an OMPL worker process;
    a costmap deleted meanwhile raises FileNotFoundError)."""
    loaded = [(target, np.load(target.path, allow_pickle=False)) for target in targets]
    return answer(PlanIn.model_validate_json(body_json), loaded)
