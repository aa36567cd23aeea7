"""RFC 9457 problem details (``application/problem+json``) for every error the service returns.

Problem types (``type``) are ``urn:terrex:problem:<slug>`` for Terrex's own errors and
``about:blank`` for plain HTTP ones (unknown route, wrong method, too large, ...), where the
title is the HTTP status phrase. docs/api.md lists them.
"""

from __future__ import annotations

import logging
from http import HTTPStatus

from fastapi import FastAPI, Request
from fastapi.exceptions import RequestValidationError
from pydantic import BaseModel
from starlette.exceptions import HTTPException
from starlette.responses import JSONResponse

from app.db import StoreBusy
from app.files import STORAGE_RETRY_AFTER_S, InsufficientStorage, is_disk_full
from app.jobs import QueueFull
from app.service.parse_pool import OverParseLimit
from app.service.work import Overloaded, WorkerLost
from app.store import Conflict, NotFound
from costmodel.core.budget import BudgetError
from costmodel.core.errors import TerrexError
from planner.errors import PlanningError

log = logging.getLogger("terrex.service")

PROBLEM_JSON = "application/problem+json"
URN = "urn:terrex:problem:"


class Problem(BaseModel):
    """RFC 9457 problem details; ``errors`` lists the fields that failed validation."""

    type: str = "about:blank"
    title: str
    status: int
    detail: str | None = None
    instance: str | None = None
    errors: list[dict] | None = None


def problem_response(status: int, detail: str | None = None, *, slug: str | None = None, title: str | None = None,
                     instance: str | None = None, headers: dict[str, str] | None = None,
                     errors: list[dict] | None = None) -> JSONResponse:
    """A problem+json response; ``slug`` None means ``type: about:blank`` (plain HTTP error)."""
    body = {"type": URN + slug if slug else "about:blank",
            "title": title or HTTPStatus(status).phrase, "status": status}
    if detail:
        body["detail"] = detail
    if instance:
        body["instance"] = instance
    if errors is not None:
        body["errors"] = errors
    return JSONResponse(body, status_code=status, headers=headers, media_type=PROBLEM_JSON)


class TooManyRequests(Exception):
    """Past a cap on what clients may hold at once (streams, queued jobs): 429 + ``Retry-After``."""

    def __init__(self, detail: str, retry_after_s: int) -> None:
        super().__init__(detail)
        self.retry_after_s = retry_after_s


def unsupported_media_type(kind: str, accepted: tuple[str, ...]) -> JSONResponse:
    """415 for a body of a media type the route does not take."""
    return problem_response(415, f"content type {kind or '(none)'!r} is not accepted here; send one of: "
                                 f"{', '.join(accepted)}", slug="unsupported-media-type")


def _field_errors(exc: RequestValidationError) -> list[dict]:
    # The offending input is left out: it can be a whole map.
    return [{"loc": [str(part) for part in error.get("loc", ())], "msg": str(error.get("msg", "")),
             "type": str(error.get("type", ""))} for error in exc.errors()]


# HTTP errors that are Terrex's own problem types (the others are about:blank)
HTTP_SLUGS = {413: ("too-large", "Request body too large")}
OVER_BUDGET = ("over-budget", "Over the cell budget")  # (slug, title) of a BudgetError

# (exception class, status, slug, title); a handler is picked by the exception's class
# hierarchy, most specific first
TERREX_ERRORS: tuple[tuple[type[Exception], int, str, str], ...] = (
    (NotFound, 404, "not-found", "Not found"),
    (Conflict, 409, "conflict", "Conflict"),
    (OverParseLimit, 413, "over-budget", "Over a parse limit"),
    (BudgetError, 413, *OVER_BUDGET),
    (TerrexError, 422, "invalid-input", "Invalid input"),
    (PlanningError, 422, "invalid-input", "Invalid input"),
)
# (exception class, status, slug, title, Retry-After in s or None: the exception's own)
RETRY_ERRORS: tuple[tuple[type[Exception], int, str, str, int | None], ...] = (
    (Overloaded, 503, "overloaded", "Service busy", None),
    (StoreBusy, 503, "store-busy", "Store busy", 1),
    (WorkerLost, 503, "worker-lost", "Worker lost", None),
    (TooManyRequests, 429, "too-many", "Too many requests", None),
    (QueueFull, 429, "too-many", "Too many requests", None),
    (InsufficientStorage, 507, "insufficient-storage", "Insufficient storage", None),
)


def install(app: FastAPI) -> None:
    """Route every error through problem details."""

    async def http_error(request: Request, exc: HTTPException) -> JSONResponse:
        slug, title = HTTP_SLUGS.get(exc.status_code, (None, None))
        slug, title = getattr(exc, "slug", slug), getattr(exc, "title", title)  # (limits.BodyTooLarge)
        return problem_response(exc.status_code, str(exc.detail) if exc.detail else None, slug=slug, title=title,
                                instance=request.url.path, headers=getattr(exc, "headers", None))

    async def validation_error(request: Request, exc: RequestValidationError) -> JSONResponse:
        errors = _field_errors(exc)
        first = errors[0] if errors else {"loc": [], "msg": "invalid request"}
        detail = f"{'.'.join(first['loc'])}: {first['msg']}" + (f" (and {len(errors) - 1} more)" if len(errors) > 1 else "")
        return problem_response(422, detail, slug="validation", title="Request validation failed",
                                instance=request.url.path, errors=errors)

    def terrex_error(status: int, slug: str, title: str):
        async def handler(request: Request, exc: Exception) -> JSONResponse:
            return problem_response(status, str(exc), slug=slug, title=title, instance=request.url.path)
        return handler

    def retry_error(status: int, slug: str, title: str, retry_after_s: int | None):
        async def handler(request: Request, exc: Exception) -> JSONResponse:
            seconds = retry_after_s if retry_after_s is not None else exc.retry_after_s
            return problem_response(status, str(exc), slug=slug, title=title, instance=request.url.path,
                                    headers={"Retry-After": str(seconds)})
        return handler

    async def internal_error(request: Request, exc: Exception) -> JSONResponse:
        if is_disk_full(exc):  # a write no store code wraps (the framework's spooled uploads)
            return await retry_error(507, "insufficient-storage", "Insufficient storage", STORAGE_RETRY_AFTER_S)(
                request, InsufficientStorage(f"the disk is full: the request could not be written ({exc})"))
        log.exception("unhandled error on %s %s", request.method, request.url.path, exc_info=exc)
        return problem_response(500, "internal error (logged by the service)", slug="internal",
                                instance=request.url.path)

    app.add_exception_handler(HTTPException, http_error)
    app.add_exception_handler(RequestValidationError, validation_error)
    for cls, status, slug, title in TERREX_ERRORS:
        app.add_exception_handler(cls, terrex_error(status, slug, title))
    for cls, status, slug, title, retry_after_s in RETRY_ERRORS:
        app.add_exception_handler(cls, retry_error(status, slug, title, retry_after_s))
    app.add_exception_handler(Exception, internal_error)
