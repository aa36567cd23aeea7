"""Request bodies to files in the store's ``tmp/`` folder, streamed (never whole in memory), with
room for them on the disk checked first (507 when there is none)."""

from __future__ import annotations

import shutil
from pathlib import Path

from fastapi import Request
from starlette.concurrency import run_in_threadpool
from starlette.datastructures import UploadFile

from app.files import check_free_space, disk_writes
from app.store import Store
from costmodel.core.errors import FormatError

MAX_FILES = 64
SPOOL_BYTES = 1 << 20  # a body is written to its file in pieces of this size
BINARY_TYPES = ("application/x-hdf5", "application/x-hdf", "application/octet-stream")


def media_type(request: Request) -> str:
    """The request's media type without parameters, lower case ('' when absent)."""
    return request.headers.get("content-type", "").split(";")[0].strip().lower()


def is_json_type(kind: str) -> bool:
    """A media type (as :func:`media_type` gives it) that is JSON, or none (taken as JSON)."""
    return kind in ("", "application/json") or (kind.startswith("application/") and kind.endswith("+json"))


def declared_length(request: Request) -> int:
    """The body's ``Content-Length`` (0 when absent or malformed)."""
    text = request.headers.get("content-length", "")
    return int(text) if text.isdigit() else 0


def _append(store: Store, request: Request, path: Path | None, pieces: list[bytes], suffix: str) -> Path:
    """Append ``pieces`` to ``path``, or to a fresh file created after checking the disk has room
    for the body's declared length; a fresh file goes again when its write fails."""
    fresh = path is None
    if path is None:
        check_free_space(store.tmp, declared_length(request), "the request body")
        path = store.temp_file(suffix)
    try:
        with disk_writes("the request body"), open(path, "ab") as out:
            for piece in pieces:
                out.write(piece)
    except BaseException:
        if fresh:
            path.unlink(missing_ok=True)
        raise
    return path


async def body_to_file(request: Request, store: Store, suffix: str = "") -> Path:
    """Stream the raw body into a fresh file; an empty body is an error. A body the disk has
    no room for (its declared length, or a write that fails) is :class:`InsufficientStorage`,
    and the file goes. The body is gathered in pieces of :data:`SPOOL_BYTES`, each written (the
    file created with the first) in a thread: hundreds of trickled bodies cost the event loop
    no file system call."""
    pending: list[bytes] = []
    held = size = 0
    path: Path | None = None
    try:
        async for chunk in request.stream():
            pending.append(chunk)
            held += len(chunk)
            size += len(chunk)
            if held >= SPOOL_BYTES:
                path = await run_in_threadpool(_append, store, request, path, pending, suffix)
                pending, held = [], 0
        if size == 0:
            raise FormatError("the request body is empty")
        path = await run_in_threadpool(_append, store, request, path, pending, suffix)
    except BaseException:
        if path is not None:
            path.unlink(missing_ok=True)
        raise
    return path


async def upload_to_file(upload: UploadFile, store: Store, suffix: str = "") -> Path:
    """Copy one multipart file part into a fresh file (in a thread; :class:`InsufficientStorage`
    as above)."""
    name = upload.filename or "(unnamed)"

    def copy() -> Path:
        check_free_space(store.tmp, upload.size or 0, f"uploaded file {name}")
        path = store.temp_file(suffix)
        try:
            with disk_writes(f"uploaded file {name}"), open(path, "wb") as out:
                shutil.copyfileobj(upload.file, out)
            if path.stat().st_size == 0:
                raise FormatError(f"uploaded file {name} is empty")
        except BaseException:
            path.unlink(missing_ok=True)
            raise
        return path

    return await run_in_threadpool(copy)


async def form(request: Request):
    """The multipart form, with bounded numbers of files and fields."""
    try:
        return await request.form(max_files=MAX_FILES, max_fields=64)
    except (AssertionError, KeyError, ValueError) as exc:  # a malformed multipart body
        raise FormatError(f"malformed multipart body: {exc}") from None


def files_of(form_data, *names: str) -> list[UploadFile]:
    """The file parts named ``names`` (in order of appearance)."""
    return [value for key, value in form_data.multi_items() if key in names and isinstance(value, UploadFile)]
