"""Costmaps: a map scored by a robot's default model or a given model version (cached)."""

from __future__ import annotations

import enum

from fastapi import APIRouter, Depends, Path, Query, Request, Response
from fastapi.responses import JSONResponse, StreamingResponse

from app.service import costmap_formats
from app.service.bodies import file_response, json_body_schema, parse_json
from app.service.context import Context, get_context
from app.service.map_payloads import native_map
from app.service.problems import unsupported_media_type
from app.service.schemas import CostmapIn, CostmapList, CostmapOut, MapIn
from app.service.uploads import is_json_type, media_type
from costmodel.budget import BudgetError, check_output_values
from costmodel.errors import TerrexError

router = APIRouter(prefix="/v1/costmaps", tags=["costmaps"])
CostmapId = Path(pattern=r"^[0-9a-f]{64}$")


class Layer(str, enum.Enum):
    mean = "mean"
    sigma = "sigma"


class Format(str, enum.Enum):
    json = "json"
    npy = "npy"
    png = "png"
    occupancy_grid = "occupancy_grid"


def map_id_of(ctx: Context, map_id: str | None, inline: MapIn | None) -> str:
    """The id of a stored map, or of an inline map after storing it."""
    if inline is None:
        ctx.store.get_map(map_id)
        return map_id
    info, _ = ctx.store.add_map(native_map(inline), "json")
    return info["id"]


def model_ref_of(ctx: Context, robot: str | None, model: str | None) -> str:
    """A model reference: the given one, or the robot's default model."""
    return model if model is not None else ctx.store.get_robot(robot)["default_model"]


def describe(ctx: Context, info: dict, cached: bool) -> dict:
    """A costmap's description: cache record, map geometry, links to its formats."""
    geometry = ctx.store.get_map(info["map_id"])
    link = f"/v1/costmaps/{info['id']}"
    return {**info, "robot": info.get("robot"), "layers": info.get("layers", ["mean"]),
            "resolution": geometry["resolution"], "origin": geometry["origin"],
            "frame": geometry["frame"], "cached": cached,
            "links": {"self": link, **{f.value: f"{link}?format={f.value}" for f in Format}}}


def costmap_for(ctx: Context, map_id: str, ref: str) -> tuple[dict, object]:
    """(description, values) of a map scored by a model, computing it when not cached."""
    info, costs, cached = ctx.scorer.costmap(map_id, ref)
    return describe(ctx, info, cached), costs


def _post(ctx: Context, body: bytes) -> dict:
    request = parse_json(CostmapIn, body)
    info, _ = costmap_for(ctx, map_id_of(ctx, request.map_id, request.map), model_ref_of(ctx, request.robot,
                                                                                         request.model))
    return CostmapOut.model_validate(info).model_dump(mode="json")


@router.post("", response_model=CostmapOut, status_code=201, openapi_extra=json_body_schema(CostmapIn),
             responses={200: {"model": CostmapOut, "description": "already computed (cached)"}},
             summary="Score a map with a robot's or a model's costs")
async def post_costmap(request: Request, ctx: Context = Depends(get_context)):
    if not is_json_type(media_type(request)):
        return unsupported_media_type(media_type(request), ("application/json",))
    info = await ctx.work.run(request, _post, ctx, await request.body())
    return JSONResponse(info, status_code=200 if info["cached"] else 201, headers={"Location": info["links"]["self"]})


@router.get("", response_model=CostmapList)
def list_costmaps(ctx: Context = Depends(get_context)) -> dict:
    return {"costmaps": [describe(ctx, info, True) for info in ctx.store.list_costmaps()]}


@router.get("/{costmap_id}", response_model=CostmapOut,
            responses={200: {"content": {"application/json": {}, "application/x-npy": {}, "image/png": {}},
                             "description": "without format: the description; format=json adds `data` (rows, "
                                            "null unknown); npy, png; occupancy_grid: nav_msgs/OccupancyGrid"}})
async def get_costmap(request: Request, costmap_id: str = CostmapId, format: Format | None = Query(None),
                      free: float = Query(costmap_formats.FREE_COST, allow_inf_nan=False,
                                          description="occupancy_grid: cost mapped to 0"),
                      lethal: float = Query(costmap_formats.LETHAL_COST, allow_inf_nan=False,
                                            description="occupancy_grid: cost mapped to 100"),
                      layer: Layer = Query(Layer.mean, description="mean (the cost) or sigma (an ensemble's σ; "
                                                                   "json, npy, png)"),
                      ctx: Context = Depends(get_context)):
    if format is Format.occupancy_grid and not lethal > free:
        raise TerrexError(f"lethal ({lethal}) must be greater than free ({free})")
    info = await ctx.work.run(request, lambda: describe(ctx, ctx.store.get_costmap(costmap_id), True))
    description = CostmapOut.model_validate(info).model_dump(mode="json")
    if format is None:
        return JSONResponse(description)
    if layer is Layer.sigma and "sigma" not in info["layers"]:
        raise TerrexError(f"costmap {costmap_id} has no sigma layer: model {info['model']} is a single network "
                          f"(σ comes from an ensemble)")
    if layer is Layer.sigma and format is Format.occupancy_grid:
        raise TerrexError("an OccupancyGrid holds the cost (layer=mean); ask for the sigma layer as json, npy or png")
    if format is Format.npy:
        suffix = "" if layer is Layer.mean else f".{layer.value}"
        return file_response(ctx.store.costmap_path(costmap_id, layer.value), "application/x-npy",
                             f"{costmap_id}{suffix}.npy", f"costmap {costmap_id}")
    if format is Format.png:
        png, rendered = await ctx.work.run(request, ctx.scorer.png, info, layer.value)
        if rendered:
            ctx.metrics.png_renders.inc()
        return Response(png, media_type="image/png")
    costs = await ctx.work.run(request, ctx.scorer.array, costmap_id, layer.value)
    if format is Format.json:
        try:
            check_output_values(costs.size, f"a {costs.shape[0]} x {costs.shape[1]} costmap as format=json")
        except BudgetError as exc:
            raise TerrexError(f"{exc}; use format=npy") from None
        chunks = costmap_formats.json_with_data(description, costmap_formats.row_pieces(costs))
    else:
        chunks = costmap_formats.json_with_data(costmap_formats.occupancy_head(costs, info),
                                                costmap_formats.occupancy_pieces(costs, free, lethal))
    return StreamingResponse(chunks, media_type="application/json")


@router.delete("/{costmap_id}", status_code=204, summary="Drop a cached costmap")
def delete_costmap(costmap_id: str = CostmapId, ctx: Context = Depends(get_context)) -> Response:
    ctx.store.delete_costmap(costmap_id)
    ctx.scorer.forget_costmaps([costmap_id])
    return Response(status_code=204)
