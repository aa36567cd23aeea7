"""Plans: minimal-cost paths between world points on a costmap (``planner.plan_world``).

A grid plan (milliseconds) runs in the shared work pool, the whole request in one hop: body
parse, costmap lookup or computation, search, the answer's JSON. An OMPL plan, which runs
for its whole time limit with Python callbacks holding the GIL, is prepared there (costmaps
found or computed) and planned in the OMPL pool's worker processes, which read the costmaps
from the store's files.
"""

from __future__ import annotations

from fastapi import APIRouter, Depends, Request, Response

from app.service.bodies import json_body_schema, parse_json
from app.service.context import Context, get_context
from app.service.plan_answers import Target, answer, answer_from_files
from app.service.problems import unsupported_media_type
from app.service.routes.costmaps import costmap_for, describe, map_id_of, model_ref_of
from app.service.schemas import MultiPlanOut, PlanIn, PlanOut
from app.service.uploads import is_json_type, media_type
from app.store import NotFound

router = APIRouter(prefix="/v1/plans", tags=["plans"])
OMPL_PREFIX = "ompl:"


def targets_of(ctx: Context, body: PlanIn) -> list[Target]:
    """The costmaps a request plans on (computed now if not cached), with the robot each
    answer names."""
    if body.costmap_id is not None:
        costmap = describe(ctx, ctx.store.get_costmap(body.costmap_id), True)
        return [Target(costmap, str(ctx.store.costmap_path(body.costmap_id)), None)]
    map_id = map_id_of(ctx, body.map_id, body.map)
    robots = body.robots if body.robots is not None else [body.robot]
    targets = []
    for robot in robots:
        costmap, _ = costmap_for(ctx, map_id, model_ref_of(ctx, robot, None if robot else body.model))
        targets.append(Target(costmap, str(ctx.store.costmap_path(costmap["id"])), robot))
    return targets


def plan_or_prepare(ctx: Context, raw: bytes) -> bytes | tuple[str, list[Target]]:
    """A grid plan's answer; for an OMPL plan, what its worker process needs."""
    body = parse_json(PlanIn, raw)
    targets = targets_of(ctx, body)
    if body.method.startswith(OMPL_PREFIX):
        return body.model_dump_json(), targets
    return answer(body, [(target, ctx.scorer.array(target.costmap["id"])) for target in targets])


@router.post("", response_model=PlanOut | MultiPlanOut, openapi_extra=json_body_schema(PlanIn),
             summary="Plan a minimal-cost path (one or several robots)",
             responses={200: {"description": "PlanOut; with `robots`, MultiPlanOut (one plan per robot). "
                                             "No path is not an error: found=false and a message."}})
async def post_plan(request: Request, ctx: Context = Depends(get_context)) -> Response:
    if not is_json_type(media_type(request)):
        return unsupported_media_type(media_type(request), ("application/json",))
    result = await ctx.work.run(request, plan_or_prepare, ctx, await request.body())
    if isinstance(result, tuple):
        try:
            result = await ctx.ompl.run(request, answer_from_files, *result)
        except FileNotFoundError:
            raise NotFound("the costmap was deleted while the plan waited") from None
    return Response(result, media_type="application/json")
