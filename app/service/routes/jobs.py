"""Jobs: training and transfer in a worker process, with progress, events and cancel."""

from __future__ import annotations

import asyncio
import json
import re

from fastapi import APIRouter, Depends, Header, Path, Query, Request
from fastapi.responses import JSONResponse, StreamingResponse
from starlette.concurrency import run_in_threadpool

from app.jobs import KINDS, STATES, TERMINAL, JobRecord
from app.jobspec import JobSpec
from app.refs import check_alias
from app.service.context import Context, get_context
from app.service.problems import TooManyRequests
from app.service.schemas import JobIn, JobList, JobOut
from costmodel import ROBOTS
from costmodel.io.profiles import FIELDS as PROFILE_FIELDS
from costmodel.core.errors import TerrexError
from costmodel.core.traversability import TRAVERSABLE

router = APIRouter(prefix="/v1/jobs", tags=["jobs"])
JobId = Path(pattern=r"^[0-9a-f]{32}$")
POLL_S = 0.25
KEEPALIVE_S = 15.0
MAX_SEQ = 2**62  # event sequence numbers (SQLite integers): a larger Last-Event-ID means "after all"
SSE_RETRY_AFTER_S = 5
DIGITS = re.compile(r"[0-9]+")


def with_links(job: JobRecord) -> dict:
    """The job's JSON with its links (what ``JobOut`` shows)."""
    link = f"/v1/jobs/{job.id}"
    return {**job.to_dict(), "links": {"self": link, "events": f"{link}/events", "cancel": f"{link}/cancel"}}


def job_spec(ctx: Context, body: JobIn) -> JobSpec:
    """The spec a worker runs, checked now so that a bad request fails before it is queued:
    the robot and datasets exist, the datasets are the robot's and have the cost, the teacher
    is pinned to a version, and the channels, window and (custom robot) profile come from the
    robot's stored profile."""
    robot = ctx.store.get_robot(body.robot).profile
    datasets = len(set(body.datasets) | set(body.val_datasets))
    if datasets > ctx.settings.max_job_datasets:
        raise TerrexError(f"a job may read at most {ctx.settings.max_job_datasets} datasets, this one names "
                          f"{datasets} (TERREX_MAX_JOB_DATASETS)")
    cost = body.cost or robot.default_cost
    if cost not in robot.cost_methods and cost != TRAVERSABLE:     # every robot has the traversability label
        raise TerrexError(f"cost: robot {body.robot!r} has no {cost!r} cost (its methods: "
                          f"{', '.join(robot.cost_methods)}, and traversable)")
    for dataset_id in body.datasets + body.val_datasets:
        dataset = ctx.store.get_dataset(dataset_id)
        if cost not in dataset.cost_methods:
            raise TerrexError(f"dataset {dataset_id} has no {cost!r} costs (it has: "
                              f"{', '.join(dataset.cost_methods)})")
        if dataset.robot != body.robot:
            raise TerrexError(f"dataset {dataset_id} holds runs of robot {dataset.robot!r}, not {body.robot!r}")
    teacher = str(ctx.store.resolve(body.teacher)) if body.teacher else None
    if body.alias:
        check_alias(body.alias, settable=True)
    custom = body.robot not in ROBOTS
    stored = robot.to_dict()
    profile = {key: stored[key] for key in PROFILE_FIELDS if key in stored} if custom else None
    return JobSpec(robot=body.robot, cost=cost, name=body.name or body.robot,
                   channels=list(body.channels or robot.channels), window=robot.window, epochs=body.epochs,
                   datasets=list(body.datasets), val_datasets=list(body.val_datasets), seed=body.seed,
                   teacher=teacher, frozen=body.frozen if body.kind == "transfer" else "auto", alias=body.alias,
                   ensemble=body.ensemble, recipe=body.recipe(), profile=profile)


@router.post("", status_code=202, response_model=JobOut, summary="Queue a training or transfer job")
def post_job(body: JobIn, ctx: Context = Depends(get_context)) -> JSONResponse:
    job = ctx.jobs.submit(body.kind, job_spec(ctx, body), max_queued=ctx.settings.max_queued_jobs)
    if ctx.runner is not None:
        ctx.runner.wake()
    return JSONResponse(JobOut.model_validate(with_links(job)).model_dump(mode="json"), status_code=202,
                        headers={"Location": f"/v1/jobs/{job.id}"})


@router.get("", response_model=JobList)
def list_jobs(state: str | None = Query(None, pattern=f"^({'|'.join(STATES)})$"),
              kind: str | None = Query(None, pattern=f"^({'|'.join(KINDS)})$"),
              limit: int = Query(100, ge=1, le=1000), ctx: Context = Depends(get_context)) -> dict:
    return {"jobs": [with_links(job) for job in ctx.jobs.list(state, kind, limit)]}


@router.get("/{job_id}", response_model=JobOut)
def get_job(job_id: str = JobId, ctx: Context = Depends(get_context)) -> dict:
    return with_links(ctx.jobs.get(job_id))


@router.post("/{job_id}/cancel", response_model=JobOut, status_code=202,
             responses={409: {"description": "the job has already ended"}},
             summary="Cancel a job (queued: at once; running: its worker is stopped)")
def cancel_job(job_id: str = JobId, ctx: Context = Depends(get_context)) -> dict:
    job = ctx.jobs.request_cancel(job_id)
    if ctx.runner is not None:
        ctx.runner.wake()
    return with_links(job)


def _sse(seq: int | None, event: str, data: dict) -> str:
    head = f"id: {seq}\n" if seq is not None else ""
    return f"{head}event: {event}\ndata: {json.dumps(data)}\n\n"


@router.get("/{job_id}/events", response_class=StreamingResponse,
            responses={200: {"content": {"text/event-stream": {}},
                             "description": "server-sent events: `state` and `progress` (one per epoch), "
                                            "then `end` with the final job; resumable with Last-Event-ID"}})
async def job_events(request: Request, job_id: str = JobId, after: int = Query(0, ge=0, le=MAX_SEQ),
                     last_event_id: str | None = Header(None, max_length=32), ctx: Context = Depends(get_context)):
    if ctx.sse_streams >= ctx.settings.max_sse_streams:
        raise TooManyRequests(f"{ctx.sse_streams} event streams are open, the most this service serves at once "
                              f"(TERREX_MAX_SSE_STREAMS); poll GET /v1/jobs/{{id}} or retry later", SSE_RETRY_AFTER_S)
    await run_in_threadpool(ctx.jobs.get, job_id)
    resumed = min(int(last_event_id), MAX_SEQ) if last_event_id and DIGITS.fullmatch(last_event_id) else 0
    start = max(after, resumed)

    async def stream():
        seq, quiet = start, 0.0
        while True:
            job = await run_in_threadpool(ctx.jobs.get, job_id)
            events = await run_in_threadpool(ctx.jobs.events, job_id, seq)
            for event in events:
                seq = event.seq
                yield _sse(seq, event.event, event.data)
            if job.state in TERMINAL:  # read before the events: every event it wrote is sent
                yield _sse(None, "end", with_links(job))
                return
            quiet = 0.0 if events else quiet + POLL_S
            if quiet >= KEEPALIVE_S:
                quiet = 0.0
                yield ": keep-alive\n\n"
            if await request.is_disconnected():
                return
            await asyncio.sleep(POLL_S)

    return CountedStream(ctx, stream(), media_type="text/event-stream",
                         headers={"Cache-Control": "no-cache", "X-Accel-Buffering": "no"})


class CountedStream(StreamingResponse):
    """A stream that holds one of the service's event-stream places from now until it ends
    (however it ends: the client may go before it starts)."""

    def __init__(self, ctx: Context, *args, **kwargs) -> None:
        super().__init__(*args, **kwargs)
        self.ctx = ctx
        ctx.sse_streams += 1

    async def __call__(self, scope, receive, send) -> None:
        try:
            await super().__call__(scope, receive, send)
        finally:
            self.ctx.sse_streams -= 1
