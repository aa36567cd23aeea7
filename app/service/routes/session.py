"""Login sessions for browsers: the token exchanged for an HttpOnly, SameSite=Strict cookie
(app/service/auth.py has the rules; docs/api.md "Authorisation")."""

from __future__ import annotations

from fastapi import APIRouter, Depends, Request, Response

from app.service.auth import SESSION_COOKIE, SESSION_PATH
from app.service.context import Context, get_context
from app.service.problems import problem_response
from app.service.schemas import SessionIn, SessionOut

router = APIRouter(prefix=SESSION_PATH, tags=["session"])


def _set_cookie(response: Response, request: Request, value: str, max_age: int) -> None:
    # "Strict" as the contract (docs/api.md) spells it; attribute values are case-insensitive
    response.set_cookie(SESSION_COOKIE, value, max_age=max_age, path="/", httponly=True,
                        samesite="Strict", secure=request.url.scheme == "https")  # type: ignore[arg-type]  # starlette types it lower-case only


@router.get("", response_model=SessionOut, summary="Whether a token is needed and this request has it (open)")
def get_session(request: Request, ctx: Context = Depends(get_context)) -> dict:
    if ctx.gate.token is None:
        return {"token_required": False, "authenticated": True}
    headers = dict(request.scope["headers"])
    return {"token_required": True, "authenticated": ctx.gate.bearer_ok(headers) or ctx.gate.session_ok(headers)}


@router.post("", status_code=204, responses={401: {"description": "the token is not the service's"}},
             summary="Log in: exchange the token for a session cookie (open)")
def post_session(body: SessionIn, request: Request, ctx: Context = Depends(get_context)) -> Response:
    if ctx.gate.token is None:  # nothing to exchange: every request is allowed
        return Response(status_code=204)
    if not ctx.gate.token_ok(body.token):
        return problem_response(401, "the token is not valid", slug="unauthorized", title="Unauthorized",
                                instance=request.url.path, headers={"WWW-Authenticate": 'Bearer realm="terrex"'})
    response = Response(status_code=204)
    _set_cookie(response, request, ctx.gate.sessions.create(), int(ctx.gate.sessions.ttl_s))
    return response


@router.delete("", status_code=204, summary="Log out: the session is forgotten and its cookie cleared (open)")
def delete_session(request: Request, ctx: Context = Depends(get_context)) -> Response:
    ctx.gate.sessions.revoke(request.cookies.get(SESSION_COOKIE))
    response = Response(status_code=204)
    _set_cookie(response, request, "", 0)
    return response
