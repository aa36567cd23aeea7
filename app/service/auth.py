"""Bearer-token authorisation of writes: with a token configured, every request that is not
a read (GET, HEAD, OPTIONS) needs ``Authorization: Bearer <token>``."""

from __future__ import annotations

import hmac

from starlette.types import ASGIApp, Receive, Scope, Send

from app.service.problems import problem_response

READ_METHODS = frozenset({"GET", "HEAD", "OPTIONS"})


class BearerTokenMiddleware:
    """Refuse writes without the configured token (401 problem+json) before any body is read."""

    def __init__(self, app: ASGIApp, token: str | None) -> None:
        self.app = app
        self.expected = f"Bearer {token}".encode() if token else None

    async def __call__(self, scope: Scope, receive: Receive, send: Send) -> None:
        if self.expected is None or scope["type"] != "http" or scope["method"] in READ_METHODS:
            await self.app(scope, receive, send)
            return
        given = dict(scope["headers"]).get(b"authorization", b"")
        if hmac.compare_digest(given, self.expected):
            await self.app(scope, receive, send)
            return
        detail = ("this service needs 'Authorization: Bearer <token>' for writes" if not given
                  else "the bearer token is not valid")
        response = problem_response(401, detail, slug="unauthorized", instance=scope["path"],
                                    headers={"WWW-Authenticate": 'Bearer realm="terrex"'})
        await response(scope, receive, send)
