"""Plans: minimal-cost paths between world points on a costmap (``planner.plan_world``)."""

from __future__ import annotations

import math

import numpy as np
from fastapi import APIRouter, Depends

from app.service.context import Context, get_context
from app.service.routes.costmaps import costmap_for, describe, map_id_of, model_ref_of
from app.service.schemas import MultiPlanOut, PlanIn, PlanOut

router = APIRouter(prefix="/v1/plans", tags=["plans"])
PLAN_OPTIONS = ("method", "objective", "connectivity", "corner_cutting", "unknown_cost", "lethal", "time_limit",
                "seed")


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


@router.post("", response_model=PlanOut | MultiPlanOut, summary="Plan a minimal-cost path (one or several robots)",
             responses={200: {"description": "PlanOut; with `robots`, MultiPlanOut (one plan per robot). "
                                             "No path is not an error: found=false and a message."}})
def post_plan(body: PlanIn, ctx: Context = Depends(get_context)) -> dict:
    if body.costmap_id is not None:
        costmap = describe(ctx, ctx.store.get_costmap(body.costmap_id), True)
        return plan_on(costmap, ctx.scorer.array(body.costmap_id), body)
    map_id = map_id_of(ctx, body.map_id, body.map)
    if body.robots is not None:
        plans = []
        for robot in body.robots:
            costmap, costs = costmap_for(ctx, map_id, model_ref_of(ctx, robot, None))
            plans.append({**plan_on(costmap, costs, body), "robot": robot})
        return {"plans": plans}
    costmap, costs = costmap_for(ctx, map_id, model_ref_of(ctx, body.robot, body.model))
    result = plan_on(costmap, costs, body)
    return {**result, "robot": body.robot or result["robot"]}
