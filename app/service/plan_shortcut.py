"""``POST /v1/plans`` in its common form without FastAPI's routing and parameter solving.

A plan is the service's most frequent request, and on the event loop FastAPI's per-request
machinery (route matching, the dependency and parameter solving, its request and exit-stack
layers) cost more than the route itself (docs/performance.md, "Where a plan's CPU goes").
This middleware, the innermost of the app's own (inside the metrics, the token gate and the
body limits, which see every plan as before), answers a plan whose request has no query string
and a JSON body (or none declared) by calling the route's own
:func:`app.service.routes.plans.serve_plan` directly. Every other form (``?format=``, another
media type, a path under a ``root_path``) goes on to FastAPI's route, which validates it as
its OpenAPI description says; the answers and their errors are the same either way.

Errors: an exception with a problem handler of the app's (app/service/problems.py, by its class
hierarchy, as Starlette's ``ExceptionMiddleware`` picks one) is answered with that handler's
problem details here; any other (an internal error) propagates to Starlette's outer error
middleware, as it does from the route. ``scope["route"]`` is the route's, so the metrics count
the plan under its template.
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any

from starlette.requests import Request
from starlette.routing import BaseRoute
from starlette.types import ASGIApp, Receive, Scope, Send

from app.service.context import Context
from app.service.negotiation import accepts_npy
from app.service.plan_answers import NPY
from app.service.routes.plans import PATH, serve_plan
from app.service.timing import mark, spans_for
from app.service.uploads import is_json_type, media_type


class PlanShortcut:
    """Serve ``POST /v1/plans`` without a query string and with a JSON body through
    :func:`~app.service.routes.plans.serve_plan`; pass everything else on to ``app``.
    ``route``: the plans route (for the metrics' label); ``handlers``: the app's exception
    handlers (``FastAPI.exception_handlers``, read at the first request)."""

    def __init__(self, app: ASGIApp, route: BaseRoute, handlers: Mapping[Any, Any]) -> None:
        self.app = app
        self.route = route
        self._handlers = handlers
        self._problems: dict[type, Any] | None = None

    def problem_handler(self, exc: Exception):
        """The app's handler of ``exc`` below ``Exception``'s (None: an internal error, for
        the outer error middleware)."""
        if self._problems is None:
            self._problems = {cls: handler for cls, handler in self._handlers.items()
                              if isinstance(cls, type) and cls is not Exception}
        for cls in type(exc).__mro__:
            if cls in self._problems:
                return self._problems[cls]
        return None

    async def __call__(self, scope: Scope, receive: Receive, send: Send) -> None:
        if (scope["type"] != "http" or scope["path"] != PATH or scope["method"] != "POST"
                or scope["query_string"] or scope.get("root_path")):
            await self.app(scope, receive, send)
            return
        request = Request(scope, receive, send)
        if not is_json_type(media_type(request)):  # the route's 415
            await self.app(scope, receive, send)
            return
        scope["route"] = self.route
        ctx: Context = scope["app"].state.context
        spans = spans_for(ctx.settings.server_timing, scope)
        mark(spans, "app")  # the middleware and the shortcut's checks
        try:
            response = await serve_plan(request, ctx, NPY if accepts_npy(request) else None, spans)
        except Exception as exc:
            handler = self.problem_handler(exc)
            if handler is None:
                raise
            response = await handler(request, exc)
            exc.__traceback__ = None  # (as Starlette's: a reused exception would keep every traceback)
        await response(scope, receive, send)
