"""Liveness, readiness and Prometheus metrics."""

from __future__ import annotations

from fastapi import APIRouter, Depends
from fastapi.responses import JSONResponse, Response

from app.seed import seed_status
from app.service.context import Context, get_context
from app.service.schemas import Live, Ready

router = APIRouter(tags=["health"])


@router.get("/v2/health/live", response_model=Live, summary="The process serves requests")
def live() -> dict:
    return {"status": "live"}


@router.get("/v2/health/ready", response_model=Ready, summary="Ready for traffic: store readable, demo models seeded",
            responses={503: {"model": Ready, "description": "not ready (yet): seeding, or the store failed"}})
def ready(ctx: Context = Depends(get_context)):
    ctx.store.ping()
    if ctx.settings.seed:
        ok, seeding = seed_status(ctx.store, ctx.jobs)
    else:
        ok, seeding = True, {"disabled": True}
    body = {"ready": ok, "seeding": seeding, "jobs": ctx.jobs.counts()}
    return JSONResponse(body, status_code=200 if ok else 503)


@router.get("/metrics", summary="Prometheus metrics (text exposition format)",
            responses={200: {"content": {"text/plain": {}}}})
def metrics(ctx: Context = Depends(get_context)) -> Response:
    body, content_type = ctx.metrics.exposition()
    return Response(body, media_type=content_type)
