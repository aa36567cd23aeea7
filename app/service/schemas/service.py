"""The session (login) and health bodies."""

from __future__ import annotations

from typing import Annotated, Any, Literal

from pydantic import BaseModel, Field

from app.service.schemas.common import Strict


class SessionIn(Strict):
    """A login: the service's token, exchanged for a session cookie."""

    token: Annotated[str, Field(min_length=1, max_length=4096)]


class SessionOut(BaseModel):
    token_required: bool = Field(description="the service has a token: /v1 needs it or a session")
    authenticated: bool = Field(description="this request may use /v1 (always true without a token)")


class Live(BaseModel):
    status: Literal["live"]


class Ready(BaseModel):
    ready: bool
    warm: bool = Field(description="the start-up warm-up has ended (planner compiled, default models loaded, "
                                   "compute and parse workers up) or run past its deadline (300 s; then "
                                   "`warming` says what is pending): until then a first costmap waits for it")
    warming: dict[str, Any] | None = Field(None, description="null once the warm-up has ended with every step "
                                           "done; else `seconds` since the start, `pending` (step: seconds it has "
                                           "run), `failed` (steps), `late` (past the deadline)")
    seeding: dict[str, Any]
    jobs: dict[str, int]
