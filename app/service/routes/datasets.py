"""Datasets: robot run files (HDF5, SPEC §3), validated with ``costmodel.read_run`` on upload, in a
parse worker process (app/service/parse_pool.py); a request's files are all checked before any
is stored."""

from __future__ import annotations

from fastapi import APIRouter, Depends, Path, Request, Response
from fastapi.responses import JSONResponse

from app.service.bodies import json_answer
from app.service.context import Context, get_context
from app.service.schemas import DatasetList, DatasetOut
from app.service.problems import unsupported_media_type
from app.service.parse_tasks import describe_dataset
from app.service.uploads import BINARY_TYPES, body_to_file, files_of, form, media_type, upload_to_file
from costmodel.core.errors import FormatError

router = APIRouter(prefix="/v1/datasets", tags=["datasets"])
DatasetId = Path(pattern=r"^[0-9a-f]{64}$")

UPLOAD_BODY = {"requestBody": {"required": True, "content": {
    "multipart/form-data": {"schema": {"type": "object", "required": ["file"], "properties": {
        "file": {"type": "array", "items": {"type": "string", "format": "binary"},
                 "description": "one or more run files (repeat the part)"}}}},
    "application/x-hdf5": {"schema": {"type": "string", "format": "binary"}}}}}


@router.post("", status_code=201, response_model=DatasetList, openapi_extra=UPLOAD_BODY,
             summary="Upload run files (multipart parts 'file', or one raw HDF5 body)")
async def post_datasets(request: Request, ctx: Context = Depends(get_context)):
    store = ctx.store
    if media_type(request) == "multipart/form-data":
        uploads = files_of(await form(request), "file")
        if not uploads:
            raise FormatError("a multipart dataset upload needs one or more 'file' parts")
        pending = [(await upload_to_file(upload, store, ".h5"), upload.filename) for upload in uploads]
    elif media_type(request) in BINARY_TYPES:
        pending = [(await body_to_file(request, store, ".h5"), request.headers.get("x-filename"))]
    else:
        return unsupported_media_type(media_type(request), ("multipart/form-data", *BINARY_TYPES))
    results = []
    try:
        described = [await ctx.parse.run(request, describe_dataset, path, filename,
                                         what=filename or "the run file") for path, filename in pending]
        for (path, _), info in zip(pending, described):  # every file checked before any is stored
            results.append(await ctx.work.run(None, store.publish_dataset, path, info))
    finally:
        for path, _ in pending:
            path.unlink(missing_ok=True)
    created = any(new for _, new in results)
    body = DatasetList.model_validate({"datasets": [record.to_dict() for record, _ in results]}).model_dump(mode="json")
    return JSONResponse(body, status_code=201 if created else 200)


@router.get("", response_model=DatasetList)
async def list_datasets(request: Request, ctx: Context = Depends(get_context)) -> Response:
    return await ctx.work.run(request, lambda: json_answer(
        DatasetList, {"datasets": [record.to_dict() for record in ctx.store.list_datasets()]}))


@router.get("/{dataset_id}", response_model=DatasetOut)
async def get_dataset(request: Request, dataset_id: str = DatasetId, ctx: Context = Depends(get_context)) -> Response:
    return await ctx.work.run(request, lambda: json_answer(DatasetOut, ctx.store.get_dataset(dataset_id).to_dict()))


@router.delete("/{dataset_id}", status_code=204)
def delete_dataset(dataset_id: str = DatasetId, ctx: Context = Depends(get_context)) -> Response:
    ctx.store.delete_dataset(dataset_id)
    return Response(status_code=204)
