"""Maps: Terrex native JSON, grid_map JSON (rosbridge), or an uploaded file.

Maps are stored as Terrex map files, addressed by the sha256 of their content: posting the
same map twice gives the same id (``201`` the first time, ``200`` after). Every upload, JSON
bodies too, is streamed to a file and read in a parse worker process (app/service/parse_pool.py).
"""

from __future__ import annotations

import shutil
from functools import partial
from pathlib import Path as FilePath

from fastapi import APIRouter, Depends, Path, Request, Response
from fastapi.responses import JSONResponse, StreamingResponse
from starlette.concurrency import run_in_threadpool

from app.service.bodies import file_response, json_answer
from app.service.context import Context, get_context
from app.service.costmap_formats import npy_bytes
from app.service.parse_tasks import convert_map
from app.service.schemas import GridMapIn, MapIn, MapList, MapOut
from app.service.problems import unsupported_media_type
from app.service.uploads import BINARY_TYPES, body_to_file, files_of, form, is_json_type, media_type, upload_to_file
from app.store import NotFound
from costmodel.core.errors import FormatError
from costmodel.core.text import MAX_LABEL, check_text

router = APIRouter(prefix="/v1/maps", tags=["maps"])
MapId = Path(pattern=r"^[0-9a-f]{64}$")
LayerName = Path(pattern=r"^[A-Za-z_][A-Za-z0-9_.-]{0,63}$")

UPLOAD_BODY = {"requestBody": {"required": True, "content": {
    "application/json": {"schema": {"oneOf": [{"$ref": "#/components/schemas/MapIn"},
                                              {"$ref": "#/components/schemas/GridMapIn"}]}},
    "application/x-hdf5": {"schema": {"type": "string", "format": "binary",
                                      "description": "a Terrex map file or run file"}},
    "multipart/form-data": {"schema": {"type": "object", "required": ["file"], "properties": {
        "file": {"type": "string", "format": "binary",
                 "description": "map file: .h5 (map or run file), or by suffix .json (native or grid_map), "
                                ".bag (grid_map), .pcd, .npy, .png (map importers)"},
        "resolution": {"type": "number", "exclusiveMinimum": 0, "description": "m per cell (.pcd, .npy, .png)"},
        "height_scale": {"type": "number", "exclusiveMinimum": 0, "description": "m per grey level (.png)"}}}}}}}
# Schemas referenced only by UPLOAD_BODY, for create_app to add to the OpenAPI components.
EXTRA_SCHEMAS = (MapIn, GridMapIn)


def _positive(text: str | None, name: str) -> float | None:
    if text is None or text == "":
        return None
    try:
        value = float(text)
    except ValueError:
        raise FormatError(f"{name} must be a number, got {text!r}") from None
    if not value > 0 or value == float("inf"):
        raise FormatError(f"{name} must be a positive number, got {text!r}")
    return value


async def _convert_and_store(request: Request, ctx: Context, path: FilePath, label: str | None,
                             **options) -> JSONResponse:
    """Read the upload at ``path`` in a parse worker (:func:`app.service.parse_tasks.convert_map`)
    into a folder of its own, then move the map file it wrote into the store; the upload and the
    folder go whatever happens."""
    folder = ctx.store.temp_folder()
    try:
        prepared = await ctx.parse.run(request, partial(convert_map, path, label, folder, **options),
                                       what=label or ("the JSON map" if options.get("json_body") else "the map file"))
        record, created = await ctx.work.run(None, ctx.store.publish_map, prepared)
    finally:
        path.unlink(missing_ok=True)
        await run_in_threadpool(shutil.rmtree, folder, True)
    info = MapOut.model_validate(record.to_dict()).model_dump(mode="json")
    return JSONResponse(info, status_code=201 if created else 200, headers={"Location": f"/v1/maps/{info['id']}"})


@router.post("", status_code=201, response_model=MapOut, openapi_extra=UPLOAD_BODY,
             summary="Store a map (native JSON, grid_map JSON, HDF5 body, or multipart file)")
async def post_map(request: Request, ctx: Context = Depends(get_context)):
    store = ctx.store
    kind = media_type(request)
    if is_json_type(kind):
        return await _convert_and_store(request, ctx, await body_to_file(request, store, ".json"), None,
                                        json_body=True)
    if kind == "multipart/form-data":
        data = await form(request)
        uploads = files_of(data, "file")
        if len(uploads) != 1:
            raise FormatError("a multipart map upload needs exactly one 'file' part")
        resolution = _positive(data.get("resolution"), "resolution")
        height_scale = _positive(data.get("height_scale"), "height_scale")
        upload = uploads[0]
        label = check_text(upload.filename, "the file name", MAX_LABEL) if upload.filename else None
        return await _convert_and_store(request, ctx, await upload_to_file(upload, store), label,
                                        resolution=resolution, height_scale=height_scale)
    if kind in BINARY_TYPES:
        return await _convert_and_store(request, ctx, await body_to_file(request, store, ".h5"), None)
    return unsupported_media_type(kind, ("application/json", "multipart/form-data", *BINARY_TYPES))


@router.get("", response_model=MapList)
async def list_maps(request: Request, ctx: Context = Depends(get_context)) -> Response:
    return await ctx.work.run(request, lambda: json_answer(
        MapList, {"maps": [record.to_dict() for record in ctx.store.list_maps()]}))


@router.get("/{map_id}", response_model=MapOut)
async def get_map(request: Request, map_id: str = MapId, ctx: Context = Depends(get_context)) -> Response:
    return await ctx.work.run(request, lambda: json_answer(MapOut, ctx.store.get_map(map_id).to_dict()))


@router.get("/{map_id}/file", response_class=StreamingResponse, summary="The map as a Terrex map file (HDF5)",
            responses={200: {"content": {"application/x-hdf5": {}}}})
def get_map_file(map_id: str = MapId, ctx: Context = Depends(get_context)) -> StreamingResponse:
    ctx.store.get_map(map_id)
    return file_response(ctx.store.map_path(map_id), "application/x-hdf5", f"{map_id}.h5", f"map {map_id}")


@router.get("/{map_id}/layers/{layer}", response_class=Response,
            summary="One layer's values as .npy (float32 [H, W], row 0 = bottom, NaN unknown)",
            responses={200: {"content": {"application/x-npy": {}}}})
async def get_map_layer(request: Request, map_id: str = MapId, layer: str = LayerName,
                        ctx: Context = Depends(get_context)) -> Response:
    def encode() -> bytes:
        terrain = ctx.scorer.terrain(map_id)  # (cached: a map is immutable, and reading one costs the GIL)
        if layer not in terrain.layers:
            raise NotFound(f"map {map_id} has no layer {layer!r} (it has: {', '.join(terrain.layers)})")
        return npy_bytes(terrain.layers[layer])

    return Response(await ctx.work.run(request, encode), media_type="application/x-npy")


@router.delete("/{map_id}", status_code=204, summary="Delete a map and its costmaps")
def delete_map(map_id: str = MapId, ctx: Context = Depends(get_context)) -> Response:
    ctx.scorer.forget_costmaps(ctx.store.delete_map(map_id))
    ctx.scorer.forget_map(map_id)
    return Response(status_code=204)
