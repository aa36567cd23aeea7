"""Liveness, readiness and Prometheus metrics.

None of them goes through a work pool or FastAPI's thread pool for synchronous routes:
liveness answers on the event loop (under ``terrex serve``, in the HTTP protocol itself), readiness and metrics read the database in a thread of
their own (``asyncio.to_thread``), so a service busy to its limits still answers them.
"""

from __future__ import annotations

import asyncio

from fastapi import APIRouter, Depends
from fastapi.responses import JSONResponse, Response

from app.seed import seed_status
from app.service.context import Context, get_context
from app.service.schemas import Live, Ready

router = APIRouter(tags=["health"])
LIVE = b'{"status":"live"}'
LIVE_PATH = "/v2/health/live"  # (``terrex serve`` answers a plain GET of it on the wire: app/service/protocol.py)


@router.get(LIVE_PATH, response_model=Live, summary="The process serves requests")
async def live() -> Response:
    return Response(LIVE, media_type="application/json")


def _readiness(ctx: Context) -> tuple[dict, bool]:
    ctx.store.ping()
    if ctx.settings.seed:
        ok, seeding = seed_status(ctx.store, ctx.jobs)
    else:
        ok, seeding = True, {"disabled": True}
    return {"ready": ok, "warm": ctx.warming.warm, "warming": ctx.warming.state(), "seeding": seeding,
            "jobs": ctx.jobs.counts()}, ok


@router.get("/v2/health/ready", response_model=Ready, summary="Ready for traffic: store readable, demo models seeded",
            responses={503: {"model": Ready, "description": "not ready (yet): seeding, or the store failed"}})
async def ready(ctx: Context = Depends(get_context)):
    body, ok = await asyncio.to_thread(_readiness, ctx)
    return JSONResponse(body, status_code=200 if ok else 503)


@router.get("/metrics", summary="Prometheus metrics (text exposition format; behind the token unless "
                                "TERREX_OPEN_METRICS=1)", responses={200: {"content": {"text/plain": {}}}})
async def metrics(ctx: Context = Depends(get_context)) -> Response:
    body, content_type = await asyncio.to_thread(ctx.metrics.exposition)
    return Response(body, media_type=content_type)
