"""Per-route request body limits, enforced while the body streams in.

A declared ``Content-Length`` over the limit is refused before reading anything; a chunked
body is counted as it arrives and refused (413) as soon as it passes the limit, so an
oversized upload never fills memory or disk.
"""

from __future__ import annotations

import re

from starlette.exceptions import HTTPException
from starlette.types import ASGIApp, Message, Receive, Scope, Send

from app.service.problems import HTTP_SLUGS, problem_response
from app.service.settings import BodyLimits

MAP_ROUTES = re.compile(r"^/v1/(maps|costmaps|plans)/?$")
MODEL_ROUTES = re.compile(r"^/v1/models/[^/]+/versions/?$")
DATASET_ROUTES = re.compile(r"^/v1/datasets/?$")


class BodyTooLarge(HTTPException):
    """Raised from ``receive`` when the body passes the limit (an HTTPException, so that the
    framework's body parsers pass it on untouched)."""

    def __init__(self, limit: int) -> None:
        super().__init__(413, f"request body exceeds this route's limit of {limit} bytes")
        self.limit = limit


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


class BodyLimitMiddleware:
    """Apply :func:`limit_for` to every HTTP request."""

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
            await self._refuse(scope, receive, send, limit)
            return
        received = 0
        started = False

        async def counting_receive() -> Message:
            nonlocal received
            message = await receive()
            if message["type"] == "http.request":
                received += len(message.get("body", b""))
                if received > limit:
                    raise BodyTooLarge(limit)
            return message

        async def tracking_send(message: Message) -> None:
            nonlocal started
            if message["type"] == "http.response.start":
                started = True
            await send(message)

        try:
            await self.app(scope, counting_receive, tracking_send)
        except BodyTooLarge:
            if started:
                raise
            await self._refuse(scope, receive, send, limit)

    @staticmethod
    async def _refuse(scope: Scope, receive: Receive, send: Send, limit: int) -> None:
        slug, title = HTTP_SLUGS[413]
        response = problem_response(413, f"request body exceeds this route's limit of {limit} bytes",
                                    slug=slug, title=title, instance=scope["path"], headers={"Connection": "close"})
        await response(scope, receive, send)
