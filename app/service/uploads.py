"""Request bodies to files in the store's ``tmp/`` folder, streamed (never whole in memory)."""

from __future__ import annotations

import shutil
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path

from fastapi import Request
from starlette.concurrency import run_in_threadpool
from starlette.datastructures import UploadFile

from app.store import Store
from costmodel.core.errors import FormatError, TerrexError

MAX_FILES = 64
BINARY_TYPES = ("application/x-hdf5", "application/x-hdf", "application/octet-stream")


def media_type(request: Request) -> str:
    """The request's media type without parameters, lower case ('' when absent)."""
    return request.headers.get("content-type", "").split(";")[0].strip().lower()


def is_json_type(kind: str) -> bool:
    """A media type (as :func:`media_type` gives it) that is JSON, or none (taken as JSON)."""
    return kind in ("", "application/json") or (kind.startswith("application/") and kind.endswith("+json"))


async def body_to_file(request: Request, store: Store, suffix: str = "") -> Path:
    """Stream the raw body into a fresh file; an empty body is an error."""
    path = store.temp_file(suffix)
    size = 0
    try:
        with open(path, "wb") as out:
            async for chunk in request.stream():
                size += len(chunk)
                out.write(chunk)
        if size == 0:
            raise FormatError("the request body is empty")
    except BaseException:
        path.unlink(missing_ok=True)
        raise
    return path


async def upload_to_file(upload: UploadFile, store: Store, suffix: str = "") -> Path:
    """Copy one multipart file part into a fresh file."""
    path = store.temp_file(suffix)
    try:
        with open(path, "wb") as out:
            await run_in_threadpool(shutil.copyfileobj, upload.file, out)
        if path.stat().st_size == 0:
            raise FormatError(f"uploaded file {upload.filename or '(unnamed)'} is empty")
    except BaseException:
        path.unlink(missing_ok=True)
        raise
    return path


async def form(request: Request):
    """The multipart form, with bounded numbers of files and fields."""
    try:
        return await request.form(max_files=MAX_FILES, max_fields=64)
    except (AssertionError, KeyError, ValueError) as exc:  # a malformed multipart body
        raise FormatError(f"malformed multipart body: {exc}") from None


def files_of(form_data, *names: str) -> list[UploadFile]:
    """The file parts named ``names`` (in order of appearance)."""
    return [value for key, value in form_data.multi_items() if key in names and isinstance(value, UploadFile)]


@contextmanager
def upload_errors(label: str | None, path: Path | None = None) -> Iterator[None]:
    """Errors about an upload's temporary file name the upload (``label``) instead; and what the
    libraries under the readers raise on corrupt bytes (h5py: OSError, KeyError, RuntimeError;
    numpy and decoders: ValueError, ArithmeticError, MemoryError) is the upload's fault, a 4xx.
    The readers themselves raise FormatError for bad content: a TypeError, IndexError or
    AttributeError out of them is a bug, a 500 (``costmodel.core.errors``)."""
    label = label or "upload"
    try:
        yield
    except TerrexError as exc:
        raise type(exc)(str(exc).replace(str(path), label) if path else str(exc)) from None
    except (OSError, ValueError, KeyError, RuntimeError, ArithmeticError, MemoryError) as exc:
        raise FormatError(f"{label}: not readable ({type(exc).__name__}: {exc})") from None
