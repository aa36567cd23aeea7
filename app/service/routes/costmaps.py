"""Costmaps: a map scored by a robot's default model, a model version or builtin:geometric
(cached); the work is :mod:`app.service.workflows.costmaps`, scoring and PNG renders in the
compute workers (:mod:`app.service.compute`)."""

from __future__ import annotations

import enum
from typing import TYPE_CHECKING

from fastapi import APIRouter, Depends, Path, Query, Request, Response
from fastapi.responses import JSONResponse, StreamingResponse

from app.refs import is_builtin, parse_ref
from app.service import compute, costmap_formats
from app.service.bodies import file_response, json_body_schema
from app.service.context import Context, get_context
from app.service.negotiation import accepts_npy
from app.service.problems import unsupported_media_type
from app.service.schemas import CostmapIn, CostmapList, CostmapOut
from app.service.uploads import is_json_type, media_type
from app.service.workflows import costmaps as workflow
from app.store import CostmapRecord
from costmodel.core.errors import TerrexError
from costmodel.core.traversability import TRAVERSABLE

if TYPE_CHECKING:
    import numpy as np

router = APIRouter(prefix="/v1/costmaps", tags=["costmaps"])
CostmapId = Path(pattern=r"^[0-9a-f]{64}$")
Format = enum.Enum("Format", {name: name for name in workflow.FORMATS}, type=str)


class Layer(str, enum.Enum):
    mean = "mean"
    sigma = "sigma"
    p_stuck = "p_stuck"


LETHAL_P_FORMATS = ("occupancy_grid", "nav2_costmap", "mcap")   # the formats that mark lethal cells


def heading_of(text: str) -> str | int:
    """The ``heading`` query: ``min``, ``all`` or a bin index."""
    return int(text) if text.isdigit() else text


def p_stuck_of(ctx: Context, info: CostmapRecord, heading: str | int) -> np.ndarray:
    """A costmap's P(not traversable) at ``heading``, for ``lethal_p``: its ``p_stuck`` layer, or
    the values themselves when a traversability model scored it (as ``terrex costmap --lethal-p``
    reads them); a 422 for a costmap that has neither."""
    if "p_stuck" in info.layers:
        return ctx.scorer.selected(info, "p_stuck", heading)
    if not is_builtin(info.model):
        ref = parse_ref(info.model)
        if ctx.store.get_model_version(ref.name, ref.tag).cost_method == TRAVERSABLE:
            return ctx.scorer.selected(info, "mean", heading)
    raise TerrexError(f"lethal_p acts on a p_stuck layer (P(not traversable)), and costmap {info.id} of model "
                      f"{info.model} has none: score the map with a traversability model (a train job's cost "
                      f"traversable), or leave out lethal_p")


@router.post("", response_model=CostmapOut, status_code=201, openapi_extra=json_body_schema(CostmapIn),
             responses={200: {"model": CostmapOut, "description": "already computed (cached)"}},
             summary="Score a map with a robot's or a model's costs")
async def post_costmap(request: Request, ctx: Context = Depends(get_context)):
    if not is_json_type(media_type(request)):
        return unsupported_media_type(media_type(request), ("application/json",))
    body = await ctx.work.run(request, workflow.stored_request, ctx, await request.body())
    info = await ctx.compute.run(request, compute.costmap, body)
    return JSONResponse(info, status_code=200 if info["cached"] else 201, headers={"Location": info["links"]["self"]})


@router.get("", response_model=CostmapList)
def list_costmaps(ctx: Context = Depends(get_context)) -> dict:
    return {"costmaps": [workflow.describe(ctx, info, True) for info in ctx.store.list_costmaps()]}


@router.get("/{costmap_id}", response_model=CostmapOut,
            responses={200: {"content": {"application/json": {}, "application/x-npy": {}, "image/png": {},
                                         "application/octet-stream": {}},
                             "description": "without format: the description; format=json adds `data` (rows, "
                                            "null unknown); npy, png; occupancy_grid, nav2_costmap, grid_map, "
                                            "grid_map_ros1: ROS messages as rosbridge JSON; mcap: a ROS 2 bag "
                                            "file (docs/api.md)"}})
async def get_costmap(request: Request, costmap_id: str = CostmapId, format: Format | None = Query(None),
                      free: float = Query(costmap_formats.FREE_COST, allow_inf_nan=False,
                                          description="occupancy_grid, nav2_costmap, mcap: cost that is free space"),
                      lethal: float = Query(costmap_formats.LETHAL_COST, allow_inf_nan=False,
                                            description="occupancy_grid, nav2_costmap, mcap: cost that is lethal"),
                      inflate: float | None = Query(None, ge=0, le=100, allow_inf_nan=False,
                                                    description="nav2_costmap, mcap: metres around a lethal cell "
                                                                "marked 253 (inscribed)"),
                      lethal_p: float | None = Query(None, ge=0, le=1, allow_inf_nan=False,
                                                     description="occupancy_grid, nav2_costmap, mcap: cells whose "
                                                                 "P(not traversable) is above it are lethal "
                                                                 "(100 / 254); needs a p_stuck layer"),
                      layer: Layer = Query(Layer.mean, description="mean (the cost), sigma (an ensemble's σ; "
                                                                   "json, npy, png) or p_stuck (P(not traversable), "
                                                                   "npy, png)"),
                      heading: str = Query("min", pattern=r"^(min|all|[0-9]{1,4})$",
                                           description="min (least cost over the heading bins), a bin k, or all "
                                                       "([K, H, W], npy only)"),
                      ctx: Context = Depends(get_context)):
    if format is not None and format.value in ("occupancy_grid", "nav2_costmap", "mcap") and not lethal > free:
        raise TerrexError(f"lethal ({lethal}) must be greater than free ({free})")
    if format is None and accepts_npy(request):  # Accept: application/x-npy is format=npy
        format = Format("npy")
    if lethal_p is not None and (format is None or format.value not in LETHAL_P_FORMATS):
        raise TerrexError(f"lethal_p marks lethal cells of {', '.join(LETHAL_P_FORMATS)}; "
                          f"format={'(none)' if format is None else format.value} has none")
    selection = heading_of(heading)
    info = await ctx.work.run(request, ctx.store.get_costmap, costmap_id)
    description = (await ctx.work.run(request, workflow.describe, ctx, info, True, selection)).model_dump(mode="json")
    if format is None:
        workflow.check_heading(info, selection)
        return JSONResponse(description)
    workflow.check_request(info, format.value, layer.value, selection)
    if format.value == "npy":
        suffix = ("" if layer is Layer.mean else f".{layer.value}") + ("" if heading == "min" else f".{heading}")
        if selection == "min" or (info.headings == 1 and selection == 0):
            return file_response(ctx.store.costmap_path(costmap_id, layer.value), "application/x-npy",
                                 f"{costmap_id}{suffix}.npy", f"costmap {costmap_id}")
        values = await ctx.work.run(request, ctx.scorer.selected, info, layer.value, selection)
        return Response(costmap_formats.npy_bytes(values), media_type="application/x-npy",
                        headers={"Content-Disposition": f'attachment; filename="{costmap_id}{suffix}.npy"'})
    if format.value == "png":
        png = ctx.scorer.cached_png(info, layer.value, selection)
        if png is None:  # drawn in a compute worker, whose cache the next request may not reach
            png, rendered = await ctx.compute.run(request, compute.png, info, layer.value, selection)
            if rendered:
                ctx.metrics.png_renders.inc()
            ctx.scorer.keep_png(info, layer.value, selection, png)
        return Response(png, media_type="image/png")
    def formatted() -> workflow.Output:
        p_stuck = p_stuck_of(ctx, info, selection) if lethal_p is not None else None
        return workflow.output(ctx, info, description, format.value, layer=layer.value, heading=selection,
                               free=free, lethal=lethal, inflate=inflate, p_stuck=p_stuck, lethal_p=lethal_p)

    out = await ctx.work.run(request, formatted)
    headers = {"Content-Disposition": f'attachment; filename="{out.filename}"'} if out.filename else None
    if isinstance(out.chunks, bytes):
        return Response(out.chunks, media_type=out.media_type, headers=headers)
    return StreamingResponse(out.chunks, media_type=out.media_type, headers=headers)


@router.delete("/{costmap_id}", status_code=204, summary="Drop a cached costmap")
def delete_costmap(costmap_id: str = CostmapId, ctx: Context = Depends(get_context)) -> Response:
    ctx.store.delete_costmap(costmap_id)
    ctx.scorer.forget_costmaps([costmap_id])
    return Response(status_code=204)
