"""Who may do what when the service has a token (``TERREX_API_TOKEN``).

Every ``/v1`` request (reads too) and ``/metrics`` (unless ``TERREX_OPEN_METRICS=1``) needs
either ``Authorization: Bearer <token>`` or the session cookie that ``POST /v1/session``
exchanges the token for; so does every write anywhere. Open: ``/v1/session`` itself, the
health routes ``/v2/health/*``, the static page at ``/`` and ``/ui/``, and the API
description (``/docs``, ``/redoc``, ``/openapi.json``: the schema holds no data).

The cookie holds a random session id, never the token; sessions live in memory (a restart
ends them) for ``session_ttl_s`` from the login. A write authenticated by the cookie must
also carry ``X-Terrex-CSRF: 1`` or an ``Origin`` whose host is the request's ``Host``: a
page of another site can send neither (SameSite=Strict already keeps the cookie off its
requests in current browsers; this covers the rest). The bearer path needs neither.
"""

from __future__ import annotations

import hmac
import secrets
import threading
import time
from collections import OrderedDict
from urllib.parse import urlsplit

from starlette.requests import cookie_parser
from starlette.types import ASGIApp, Receive, Scope, Send

from app.service.problems import problem_response

READ_METHODS = frozenset({"GET", "HEAD", "OPTIONS"})
SESSION_COOKIE = "terrex_session"
CSRF_HEADER = b"x-terrex-csrf"
SESSION_PATH = "/v1/session"
MAX_SESSIONS = 1024


class Sessions:
    """Login sessions: random ids with an absolute expiry, in memory, at most ``MAX_SESSIONS``
    (the oldest go first)."""

    def __init__(self, ttl_s: float) -> None:
        self.ttl_s = ttl_s
        self._expiry: OrderedDict[str, float] = OrderedDict()
        self._lock = threading.Lock()

    def create(self) -> str:
        session = secrets.token_urlsafe(32)
        with self._lock:
            self._expiry[session] = time.monotonic() + self.ttl_s
            while len(self._expiry) > MAX_SESSIONS:
                self._expiry.popitem(last=False)
        return session

    def valid(self, session: str | None) -> bool:
        if not session:
            return False
        with self._lock:
            expiry = self._expiry.get(session)
            if expiry is not None and expiry <= time.monotonic():
                del self._expiry[session]
                expiry = None
        return expiry is not None

    def revoke(self, session: str | None) -> None:
        with self._lock:
            self._expiry.pop(session or "", None)


def session_of(headers: dict[bytes, bytes]) -> str | None:
    """The session id in a request's ``Cookie`` header, if any."""
    raw = headers.get(b"cookie")
    return cookie_parser(raw.decode("latin-1")).get(SESSION_COOKIE) if raw else None


def needs_auth(method: str, path: str, open_metrics: bool) -> bool:
    """Whether a request needs the token (or a session) when one is configured."""
    if path == SESSION_PATH:
        return False
    if method not in READ_METHODS:
        return True
    return path.startswith("/v1/") or path == "/v1" or (path == "/metrics" and not open_metrics)


def same_origin(headers: dict[bytes, bytes]) -> bool:
    """``Origin`` names the host the request was sent to (``Host``)."""
    origin, host = headers.get(b"origin"), headers.get(b"host")
    if not origin or not host:
        return False
    try:
        netloc = urlsplit(origin.decode("latin-1")).netloc
    except ValueError:
        return False
    return bool(netloc) and netloc.lower() == host.decode("latin-1").lower()


class Gate:
    """The configured token and the login sessions: who a request's credentials are."""

    def __init__(self, token: str | None, sessions: Sessions, open_metrics: bool) -> None:
        self.token = token
        self.sessions = sessions
        self.open_metrics = open_metrics
        self._bearer = f"Bearer {token}".encode() if token else None

    def bearer_ok(self, headers: dict[bytes, bytes]) -> bool:
        given = headers.get(b"authorization")
        return given is not None and self._bearer is not None and hmac.compare_digest(given, self._bearer)

    def session_ok(self, headers: dict[bytes, bytes]) -> bool:
        return self.sessions.valid(session_of(headers))

    def token_ok(self, given: str) -> bool:
        """A login's token is the configured one (constant-time)."""
        return self.token is not None and hmac.compare_digest(given.encode(), self.token.encode())


class AuthMiddleware:
    """Refuse requests without the token or a session (401) and cookie-authenticated
    writes without the CSRF header or a same-origin ``Origin`` (403), before any body is read."""

    def __init__(self, app: ASGIApp, gate: Gate) -> None:
        self.app = app
        self.gate = gate

    async def __call__(self, scope: Scope, receive: Receive, send: Send) -> None:
        gate = self.gate
        if (gate.token is None or scope["type"] != "http"
                or not needs_auth(scope["method"], scope["path"], gate.open_metrics)):
            await self.app(scope, receive, send)
            return
        headers = dict(scope["headers"])
        if b"authorization" in headers:
            if gate.bearer_ok(headers):
                await self.app(scope, receive, send)
                return
            await self._refuse(scope, receive, send, 401, "the bearer token is not valid")
        elif gate.session_ok(headers):
            if scope["method"] in READ_METHODS or headers.get(CSRF_HEADER) == b"1" or same_origin(headers):
                await self.app(scope, receive, send)
                return
            await self._refuse(scope, receive, send, 403, "a write with the session cookie needs the header "
                                                          "'X-Terrex-CSRF: 1' (or a same-origin Origin)")
        else:
            await self._refuse(scope, receive, send, 401, "this service needs 'Authorization: Bearer <token>' "
                                                          "or a session cookie (POST /v1/session)")

    @staticmethod
    async def _refuse(scope: Scope, receive: Receive, send: Send, status: int, detail: str) -> None:
        headers = {}
        if scope["method"] not in READ_METHODS:  # its body is not read: the connection cannot go on
            headers["Connection"] = "close"
        if status == 401:
            headers["WWW-Authenticate"] = 'Bearer realm="terrex"'
        response = problem_response(status, detail, slug="unauthorized" if status == 401 else "forbidden",
                                    title="Unauthorized" if status == 401 else "Forbidden",
                                    instance=scope["path"], headers=headers)
        await response(scope, receive, send)
