"""What the route handlers share: settings, store, jobs, the costmap scorer, metrics, the
token gate, the work pools and the parse workers: :class:`Context`, which extends
:class:`app.service.core.Core` (the part the costmap workflows need, which a compute worker
process has too)."""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import TYPE_CHECKING

from fastapi import Request

from app.jobs import JobRunner, Jobs
from app.service.auth import Gate
from app.service.core import Core
from app.service.metrics import Metrics
from app.service.parse_pool import ParsePool
from app.service.warming import Warming
from app.service.work import WorkPool

if TYPE_CHECKING:
    from app.service.compute import Compute
    from app.service.plan_answers import PlanCaches


@dataclass
class Context(Core):
    jobs: Jobs
    metrics: Metrics
    gate: Gate
    work: WorkPool        # costmaps, grid plans, PNG renders, map and file imports
    ompl: WorkPool        # OMPL plans, in processes (each runs for its whole time limit)
    parse: ParsePool      # uploads read and converted in worker processes, within limits
    compute: Compute      # scoring and PNG renders, in worker processes (or the work pool's threads)
    runner: JobRunner | None = None
    plan_caches: PlanCaches | None = None  # grid plans' prepared costmaps and goals' fields (None: none)
    sse_streams: int = 0  # open /v1/jobs/{id}/events streams (changed on the event loop only)
    warming: Warming = field(default_factory=Warming)  # the start-up warm-up's steps (readiness's warm, warming)


async def get_context(request: Request) -> Context:
    """FastAPI dependency: the app's Context (async: FastAPI runs it on the event loop, not
    through its thread pool)."""
    return request.app.state.context
