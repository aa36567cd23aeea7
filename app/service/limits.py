"""Per-route request body limits, enforced while the body streams in.

A declared ``Content-Length`` over the limit is refused before reading anything; a chunked
body is counted as it arrives and refused (413) as soon as it passes the limit, so an
oversized upload never fills memory or disk. A JSON body on the map routes is also counted
in JSON values as it arrives (app/service/map_payloads.py): a body of more values than a
map may hold is refused before the framework parses it.
"""

from __future__ import annotations

import re

from starlette.exceptions import HTTPException
from starlette.types import ASGIApp, Message, Receive, Scope, Send

from app.service.map_payloads import json_values_bound, json_values_in, too_many_values
from app.service.problems import HTTP_SLUGS, OVER_BUDGET, problem_response
from app.service.settings import BodyLimits
from app.service.uploads import is_json_type

MAP_ROUTES = re.compile(r"^/v1/(maps|costmaps|plans)/?$")
MODEL_ROUTES = re.compile(r"^/v1/models/[^/]+/versions/?$")
DATASET_ROUTES = re.compile(r"^/v1/datasets/?$")


class BodyTooLarge(HTTPException):
    """Raised from ``receive`` when the body passes a limit (an HTTPException, so that the
    framework's body parsers pass it on untouched)."""

    def __init__(self, detail: str, slug: str, title: str) -> None:
        super().__init__(413, detail)
        self.slug = slug
        self.title = title


def over_bytes(limit: int) -> BodyTooLarge:
    slug, title = HTTP_SLUGS[413]
    return BodyTooLarge(f"request body exceeds this route's limit of {limit} bytes", slug, title)


def over_values() -> BodyTooLarge:
    return BodyTooLarge(too_many_values("the JSON body"), *OVER_BUDGET)


def limit_for(limits: BodyLimits, method: str, path: str) -> int:
    """The body limit in bytes of one request."""
    if method == "POST":
        if MAP_ROUTES.match(path):
            return limits.maps
        if MODEL_ROUTES.match(path):
            return limits.models
        if DATASET_ROUTES.match(path):
            return limits.datasets
    return limits.other


def counts_json_values(scope: Scope) -> bool:
    """A JSON body to a map route: its values are counted as it streams in."""
    if scope["method"] != "POST" or not MAP_ROUTES.match(scope["path"]):
        return False
    kind = dict(scope["headers"]).get(b"content-type", b"").decode("latin-1").split(";")[0].strip().lower()
    return is_json_type(kind)


class BodyLimitMiddleware:
    """Apply :func:`limit_for` (and the JSON values bound) to every HTTP request."""

    def __init__(self, app: ASGIApp, limits: BodyLimits) -> None:
        self.app = app
        self.limits = limits

    async def __call__(self, scope: Scope, receive: Receive, send: Send) -> None:
        if scope["type"] != "http":
            await self.app(scope, receive, send)
            return
        limit = limit_for(self.limits, scope["method"], scope["path"])
        declared = dict(scope["headers"]).get(b"content-length")
        if declared is not None and declared.isdigit() and int(declared) > limit:
            await self._refuse(scope, receive, send, over_bytes(limit))
            return
        max_values = json_values_bound() if counts_json_values(scope) else None
        received = values = 0
        started = False

        async def counting_receive() -> Message:
            nonlocal received, values
            message = await receive()
            if message["type"] == "http.request":
                body = message.get("body", b"")
                received += len(body)
                if received > limit:
                    raise over_bytes(limit)
                if max_values is not None:
                    values += json_values_in(body)
                    if values > max_values:
                        raise over_values()
            return message

        async def tracking_send(message: Message) -> None:
            nonlocal started
            if message["type"] == "http.response.start":
                started = True
            await send(message)

        try:
            await self.app(scope, counting_receive, tracking_send)
        except BodyTooLarge as exc:
            if started:
                raise
            await self._refuse(scope, receive, send, exc)

    @staticmethod
    async def _refuse(scope: Scope, receive: Receive, send: Send, exc: BodyTooLarge) -> None:
        response = problem_response(413, exc.detail, slug=exc.slug, title=exc.title, instance=scope["path"],
                                    headers={"Connection": "close"})
        await response(scope, receive, send)
