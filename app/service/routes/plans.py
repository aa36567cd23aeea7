"""Plans: minimal-cost paths between world points on a costmap (``planner.plan_world``).

A grid plan (milliseconds) runs in the shared work pool, the whole request in one hop: body
parse, costmap lookup or computation, search, the answer's JSON. An OMPL plan, which runs
for its whole time limit, is parsed there and planned in its own pool.
"""

from __future__ import annotations

import math

import numpy as np
from fastapi import APIRouter, Depends, Request, Response

from app.service.bodies import json_body_schema, parse_json
from app.service.context import Context, get_context
from app.service.problems import unsupported_media_type
from app.service.routes.costmaps import costmap_for, describe, map_id_of, model_ref_of
from app.service.schemas import MultiPlanOut, PlanIn, PlanOut
from app.service.uploads import is_json_type, media_type

router = APIRouter(prefix="/v1/plans", tags=["plans"])
PLAN_OPTIONS = ("method", "objective", "connectivity", "corner_cutting", "unknown_cost", "lethal", "time_limit",
                "seed")
OMPL_PREFIX = "ompl:"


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


def plan(ctx: Context, body: PlanIn) -> bytes:
    """The answer to one plan request, as JSON bytes."""
    if body.costmap_id is not None:
        costmap = describe(ctx, ctx.store.get_costmap(body.costmap_id), True)
        return PlanOut.model_validate(plan_on(costmap, ctx.scorer.array(body.costmap_id), body)).model_dump_json()
    map_id = map_id_of(ctx, body.map_id, body.map)
    if body.robots is not None:
        plans = []
        for robot in body.robots:
            costmap, costs = costmap_for(ctx, map_id, model_ref_of(ctx, robot, None))
            plans.append({**plan_on(costmap, costs, body), "robot": robot})
        return MultiPlanOut.model_validate({"plans": plans}).model_dump_json()
    costmap, costs = costmap_for(ctx, map_id, model_ref_of(ctx, body.robot, body.model))
    result = plan_on(costmap, costs, body)
    return PlanOut.model_validate({**result, "robot": body.robot or result["robot"]}).model_dump_json()


def plan_or_defer(ctx: Context, raw: bytes) -> bytes | PlanIn:
    """The answer of a grid plan; an OMPL plan's parsed request, for the OMPL pool."""
    body = parse_json(PlanIn, raw)
    return body if body.method.startswith(OMPL_PREFIX) else plan(ctx, body)


@router.post("", response_model=PlanOut | MultiPlanOut, openapi_extra=json_body_schema(PlanIn),
             summary="Plan a minimal-cost path (one or several robots)",
             responses={200: {"description": "PlanOut; with `robots`, MultiPlanOut (one plan per robot). "
                                             "No path is not an error: found=false and a message."}})
async def post_plan(request: Request, ctx: Context = Depends(get_context)) -> Response:
    if not is_json_type(media_type(request)):
        return unsupported_media_type(media_type(request), ("application/json",))
    answer = await ctx.work.run(request, plan_or_defer, ctx, await request.body())
    if isinstance(answer, PlanIn):
        answer = await ctx.ompl.run(request, plan, ctx, answer)
    return Response(answer, media_type="application/json")
