"""The model registry: immutable integer versions, aliases, weights download.

A version is uploaded as multipart form data: part ``weights`` (a safetensors file, never a
pickle) and part ``card`` (the JSON model card, as a file or a text field). It is validated
by loading it with ``costmodel.load_model`` before it is accepted.
"""

from __future__ import annotations

import shutil

from fastapi import APIRouter, Depends, Path, Query, Request, Response
from fastapi.responses import JSONResponse, StreamingResponse
from starlette.concurrency import run_in_threadpool
from starlette.datastructures import UploadFile

from app.refs import ALIAS_PATTERN, NAME_PATTERN
from app.service.bodies import file_response
from app.service.context import Context, get_context
from app.service.problems import unsupported_media_type
from app.service.schemas import AliasIn, AliasOut, ModelList, ModelOut, ModelVersionOut
from app.service.uploads import files_of, form, media_type, upload_to_file
from costmodel.io.model_files import CARD_FILE, WEIGHTS_FILE
from costmodel.core.errors import FormatError

router = APIRouter(prefix="/v1/models", tags=["models"])
ModelName = Path(pattern=f"^{NAME_PATTERN}$")
Tag = Path(pattern=f"^({ALIAS_PATTERN}|[1-9][0-9]{{0,8}})$", description="version number or alias")
AliasName = Path(pattern=f"^{ALIAS_PATTERN}$")
VersionNumber = Path(ge=1, le=999_999_999)
Force = Query(False, description="delete even what a robot's default model resolves to (else 409)")

UPLOAD_BODY = {"requestBody": {"required": True, "content": {"multipart/form-data": {"schema": {
    "type": "object", "required": ["weights", "card"],
    "properties": {"weights": {"type": "string", "format": "binary", "description": "model.safetensors"},
                   "card": {"type": "string", "format": "binary", "description": "card.json (file or text)"}}}}}}}


@router.get("", response_model=ModelList)
def list_models(ctx: Context = Depends(get_context)) -> dict:
    return {"models": [record.to_dict() for record in ctx.store.list_models()]}


@router.get("/{name}", response_model=ModelOut)
def get_model(name: str = ModelName, ctx: Context = Depends(get_context)) -> dict:
    return ctx.store.get_model(name).to_dict()


@router.delete("/{name}", status_code=204, responses={409: {"description": "a robot's default model"}},
               summary="Delete every version and alias of a model, and their cached costmaps")
def delete_model(name: str = ModelName, force: bool = Force, ctx: Context = Depends(get_context)) -> Response:
    ctx.scorer.forget_costmaps(ctx.store.delete_model(name, force=force))
    ctx.scorer.forget_model(name)
    return Response(status_code=204)


@router.post("/{name}/versions", status_code=201, response_model=ModelVersionOut, openapi_extra=UPLOAD_BODY,
             summary="Upload a new immutable version (safetensors weights + JSON card)")
async def post_version(request: Request, name: str = ModelName, ctx: Context = Depends(get_context)):
    if media_type(request) != "multipart/form-data":
        return unsupported_media_type(media_type(request), ("multipart/form-data (parts 'weights' and 'card')",))
    data = await form(request)
    weights = files_of(data, "weights")
    card = data.get("card")
    if len(weights) != 1 or card is None:
        raise FormatError("a model upload needs exactly one 'weights' file part and one 'card' part")
    folder = ctx.store.temp_folder()
    try:
        shutil.move(await upload_to_file(weights[0], ctx.store), folder / WEIGHTS_FILE)
        card_bytes = await card.read() if isinstance(card, UploadFile) else card.encode()
        (folder / CARD_FILE).write_bytes(card_bytes)
        version = await ctx.work.run(request, ctx.store.add_model_version, name, folder)
    finally:
        await run_in_threadpool(shutil.rmtree, folder, True)
    return JSONResponse(ModelVersionOut.model_validate(version.to_dict()).model_dump(mode="json"), status_code=201,
                        headers={"Location": f"/v1/models/{name}/versions/{version.version}"})


@router.get("/{name}/versions/{tag}", response_model=ModelVersionOut)
def get_version(name: str = ModelName, tag: str = Tag, ctx: Context = Depends(get_context)) -> dict:
    return ctx.store.get_model_version(name, tag).to_dict()


@router.get("/{name}/versions/{tag}/weights", response_class=StreamingResponse,
            responses={200: {"content": {"application/octet-stream": {}}, "description": "model.safetensors"}})
def get_weights(name: str = ModelName, tag: str = Tag, ctx: Context = Depends(get_context)) -> StreamingResponse:
    ref, folder = ctx.store.model_dir(f"{name}@{tag}")
    return file_response(folder / WEIGHTS_FILE, "application/octet-stream", f"{ref.name}-{ref.version}.safetensors",
                         f"model {ref}")


@router.get("/{name}/versions/{tag}/card", summary="The model card (JSON)")
def get_card(name: str = ModelName, tag: str = Tag, ctx: Context = Depends(get_context)) -> dict:
    return ctx.store.get_model_version(name, tag).card


@router.delete("/{name}/versions/{version}", status_code=204, responses={409: {"description": "a robot's default model"}},
               summary="Delete one version (its number is never reused), its aliases and cached costmaps")
def delete_version(name: str = ModelName, version: int = VersionNumber, force: bool = Force,
                   ctx: Context = Depends(get_context)) -> Response:
    ctx.scorer.forget_costmaps(ctx.store.delete_model_version(name, version, force=force))
    ctx.scorer.forget_model(name)
    return Response(status_code=204)


@router.put("/{name}/aliases/{alias}", response_model=AliasOut, summary="Point an alias at a version")
def put_alias(body: AliasIn, name: str = ModelName, alias: str = AliasName, ctx: Context = Depends(get_context)) -> dict:
    return ctx.store.set_alias(name, alias, body.version).to_dict()


@router.delete("/{name}/aliases/{alias}", status_code=204, responses={409: {"description": "a robot's default model"}})
def delete_alias(name: str = ModelName, alias: str = AliasName, force: bool = Force,
                 ctx: Context = Depends(get_context)) -> Response:
    ctx.store.delete_alias(name, alias, force=force)
    return Response(status_code=204)
