"""Plans: minimal-cost paths between world points on a costmap (``planner.plan_world``).

A grid plan (milliseconds) runs in the shared work pool, the whole request in one hop: body
parse, costmap lookup or computation, search, the answer's JSON. An OMPL plan, which runs
for its whole time limit with Python callbacks holding the GIL, is prepared there (costmaps
found or computed) and planned in the OMPL pool's worker processes, which read the costmaps
from the store's files. The work is :mod:`app.service.workflows.planning`.
"""

from __future__ import annotations

import enum

from fastapi import APIRouter, Query, Request, Response

from app.service.bodies import json_body_schema, parse_json
from app.service.context import Context
from app.service.negotiation import accepts_npy
from app.service.plan_answers import NPY, Answer, answer_from_files
from costmodel.ros.outputs import PATH_FORMATS
from app.service.problems import unsupported_media_type
from app.service.schemas import MultiPlanOut, PlanIn, PlanOut
from app.service.timing import Spans, mark, spans_for
from app.service.uploads import is_json_type, media_type
from app.service.workflows.planning import plan_or_prepare
from app.store import NotFound

PATH = "/v1/plans"
router = APIRouter(prefix=PATH, tags=["plans"])
PathFormat = enum.Enum("PathFormat", {name: name for name in PATH_FORMATS}, type=str)


@router.post("", response_model=PlanOut | MultiPlanOut, openapi_extra=json_body_schema(PlanIn),
             summary="Plan a minimal-cost path (one or several robots)",
             responses={200: {"description": "PlanOut; with `robots`, MultiPlanOut (one plan per robot); with "
                                             "format=path or path_ros1, a nav_msgs/Path (rosbridge JSON); "
                                             "with Accept: application/x-npy, the poses as a float64 [N, 4] "
                                             ".npy (x, y, yaw, cost) and the plan's other fields as JSON in "
                                             "the Terrex-Plan header. No path is not an error: found=false "
                                             "and a message.",
                                  "content": {"application/json": {}, "application/x-npy": {}}}})
async def post_plan(request: Request, format: PathFormat | None = Query(None, description="path or path_ros1: "
                                                                         "the path as nav_msgs/Path")) -> Response:
    ctx: Context = request.app.state.context  # (get_context's, without a dependency for FastAPI to solve)
    spans = spans_for(ctx.settings.server_timing, request.scope)
    mark(spans, "app")  # the middleware, routing and the context
    if not is_json_type(media_type(request)):
        return unsupported_media_type(media_type(request), ("application/json",))
    fmt = format.value if format is not None else NPY if accepts_npy(request) else None
    return await serve_plan(request, ctx, fmt, spans)


async def serve_plan(request: Request, ctx: Context, fmt: str | None, spans: Spans | None) -> Response:
    """The answer of a plan request whose media type and ``fmt`` (an answer format or None)
    have been checked: its body read here, parsed and planned in the work pool (an OMPL plan
    then in the OMPL pool). Errors are raised for the app's problem handlers. Shared by the
    route and :class:`app.service.plan_shortcut.PlanShortcut`."""
    raw = await request.body()
    mark(spans, "body")

    def plan() -> Answer | tuple:
        mark(spans, "to_thread")  # queued for a work thread, and its start
        body = parse_json(PlanIn, raw)
        mark(spans, "parse")
        return plan_or_prepare(ctx, body, fmt, spans)

    result = await ctx.work.run(request, plan)
    mark(spans, "to_loop")  # the thread's end to the event loop's resuming the route
    if isinstance(result, tuple):
        try:
            result = await ctx.ompl.run(request, answer_from_files, *result, fmt)
        except FileNotFoundError:
            raise NotFound("the costmap was deleted while the plan waited") from None
    headers = {} if result.plan is None else {"Terrex-Plan": result.plan}
    if spans is not None:
        headers["Server-Timing"] = spans.header()
    return Response(result.body, media_type=result.media_type, headers=headers)
