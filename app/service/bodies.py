"""Request bodies parsed off the event loop, and files streamed from an open handle.

The map routes (maps, costmaps, plans) take bodies of up to hundreds of MB (inline maps):
they read the raw body and parse it in a work pool with pydantic (:func:`parse_json`), so
the event loop never spends a large body's parse, with FastAPI's 422 for schema errors.
"""

from __future__ import annotations

import os
from pathlib import Path
from typing import TypeVar

from fastapi.exceptions import RequestValidationError
from pydantic import BaseModel, ValidationError
from starlette.responses import Response, StreamingResponse

from app.store import NotFound

M = TypeVar("M", bound=BaseModel)
# A file answer's pieces: each costs the event loop a hand-off to a thread and back and a write,
# so a 512² costmap (1 MiB) goes in one (16 of 64 KiB made the loop wait for the GIL 16 times).
CHUNK = 1 << 20


def json_body_schema(model: type[BaseModel]) -> dict:
    """``openapi_extra`` declaring a JSON request body of ``model`` (the route reads it itself)."""
    return {"requestBody": {"required": True, "content": {"application/json": {
        "schema": {"$ref": f"#/components/schemas/{model.__name__}"}}}}}


def parse_json(model: type[M], body: bytes) -> M:
    """``body`` (JSON text) as ``model``; schema errors as FastAPI reports them (422)."""
    try:
        return model.model_validate_json(body)
    except ValidationError as exc:
        errors = [{**error, "loc": ("body", *error.get("loc", ()))} for error in exc.errors(include_url=False, include_input=False)]
        raise RequestValidationError(errors) from None


def json_answer(model: type[BaseModel], data: dict, status_code: int = 200) -> Response:
    """``data`` validated as ``model`` and written as JSON bytes here (in a work thread): FastAPI
    would validate a route's answer in a thread and then serialise it on the event loop."""
    return Response(model.model_validate(data).model_dump_json().encode(), status_code=status_code,
                    media_type="application/json")


def file_response(path: Path, media_type: str, filename: str, what: str) -> StreamingResponse:
    """Stream a store file from a handle opened now: a delete racing the download cannot cut
    it off (the open file outlives its name)."""
    try:
        handle = open(path, "rb")
    except FileNotFoundError:
        raise NotFound(f"no {what} (deleted)") from None
    size = os.fstat(handle.fileno()).st_size

    def chunks():
        with handle:
            while chunk := handle.read(CHUNK):
                yield chunk

    return StreamingResponse(chunks(), media_type=media_type,
                             headers={"Content-Length": str(size),
                                      "Content-Disposition": f'attachment; filename="{filename}"'})
