"""What the route handlers share: settings, store, jobs, the costmap scorer, metrics."""

from __future__ import annotations

from dataclasses import dataclass

from fastapi import Request

from app.jobs import JobRunner, Jobs
from app.service.metrics import Metrics
from app.service.scoring import Scorer
from app.service.settings import Settings
from app.store import Store


@dataclass
class Context:
    settings: Settings
    store: Store
    jobs: Jobs
    scorer: Scorer
    metrics: Metrics
    runner: JobRunner | None = None


def get_context(request: Request) -> Context:
    """FastAPI dependency: the app's Context."""
    return request.app.state.context
