"""Prometheus metrics at ``/metrics``: requests and latency by route, jobs by state, the
work pools, PNG renders.

A request whose client went away before its answer (a disconnect mid-body, or a queued
request given up) counts under status ``499`` (nginx's "client closed request"), one cut
off by a deadline (app/service/protocol.py) under ``408``: neither is the service's error.
"""

from __future__ import annotations

import time
from collections.abc import Callable, Iterable

from prometheus_client import CONTENT_TYPE_LATEST, CollectorRegistry, Counter, Histogram, generate_latest
from prometheus_client.core import CounterMetricFamily, GaugeMetricFamily
from starlette.requests import ClientDisconnect
from starlette.types import ASGIApp, Message, Receive, Scope, Send

from app.service.protocol import TIMED_OUT
from app.service.timing import BEGAN
from app.service.parse_pool import ParsePool
from app.service.work import WorkPool

METHODS = frozenset({"GET", "HEAD", "OPTIONS", "POST", "PUT", "PATCH", "DELETE"})
LATENCY_BUCKETS = (0.005, 0.01, 0.025, 0.05, 0.1, 0.25, 0.5, 1.0, 2.5, 5.0, 10.0, 30.0)


class JobsCollector:
    """``terrex_jobs{state}``: read from the database at each scrape."""

    def __init__(self, counts: Callable[[], dict[str, int]]) -> None:
        self.counts = counts

    def collect(self):
        family = GaugeMetricFamily("terrex_jobs", "Jobs by state", labels=["state"])
        for state, n in self.counts().items():
            family.add_metric([state], n)
        yield family


class PoolsCollector:
    """``terrex_work_in_flight{pool}`` and ``terrex_work_refused_total{pool}`` of the work pools."""

    def __init__(self, pools: Iterable[WorkPool | ParsePool]) -> None:
        self.pools = list(pools)

    def collect(self):
        in_flight = GaugeMetricFamily("terrex_work_in_flight", "Tasks running or waiting in a work pool",
                                      labels=["pool"])
        refused = CounterMetricFamily("terrex_work_refused", "Requests refused with 503: the work pool was full",
                                      labels=["pool"])
        for pool in self.pools:
            in_flight.add_metric([pool.name], pool.in_flight)
            refused.add_metric([pool.name], pool.refused)
        yield in_flight
        yield refused


class Metrics:
    """One registry per app (tests build several apps in one process)."""

    def __init__(self, job_counts: Callable[[], dict[str, int]], pools: Iterable[WorkPool | ParsePool] = ()) -> None:
        self.registry = CollectorRegistry()
        self.requests = Counter("terrex_http_requests", "HTTP requests by method, route template and status",
                                ["method", "route", "status"], registry=self.registry)
        self.latency = Histogram("terrex_http_request_duration_seconds", "HTTP request latency by route template",
                                 ["method", "route"], buckets=LATENCY_BUCKETS, registry=self.registry)
        self.registry.register(JobsCollector(job_counts))
        self.registry.register(PoolsCollector(pools))
        self.png_renders = Counter("terrex_png_renders", "Costmap PNGs rendered (not served from the PNG cache)",
                                   registry=self.registry)

    def recorder(self, method: str, route: str, status: int) -> Callable[[float], None]:
        """Count and time (seconds) a request answered outside the application (the liveness
        GET answered on the wire), under these labels."""
        requests, latency = self.requests.labels(method, route, str(status)), self.latency.labels(method, route)

        def record(seconds: float) -> None:
            requests.inc()
            latency.observe(seconds)

        return record

    def exposition(self) -> tuple[bytes, str]:
        """The text exposition format and its content type."""
        return generate_latest(self.registry), CONTENT_TYPE_LATEST


class MetricsMiddleware:
    """Count and time every HTTP request under its route template (``unmatched`` for none)."""

    def __init__(self, app: ASGIApp, metrics: Metrics) -> None:
        self.app = app
        self.metrics = metrics

    async def __call__(self, scope: Scope, receive: Receive, send: Send) -> None:
        if scope["type"] != "http":
            await self.app(scope, receive, send)
            return
        status, started = 500, False
        gone = False  # the client left before the answer began
        scope[BEGAN] = time.perf_counter_ns()
        start = time.perf_counter()

        async def tracking_receive() -> Message:
            nonlocal gone
            message = await receive()
            if message["type"] == "http.disconnect" and not started:
                gone = True
            return message

        async def tracking_send(message: Message) -> None:
            nonlocal status, started
            if message["type"] == "http.response.start":
                status, started = message["status"], True
            await send(message)

        try:
            await self.app(scope, tracking_receive, tracking_send)
        except ClientDisconnect:  # nobody to answer: not an error of the service
            gone = True
        finally:
            if gone:
                status = 408 if scope.get(TIMED_OUT) else 499
            route = getattr(scope.get("route"), "path", None) or "unmatched"
            method = scope["method"] if scope["method"] in METHODS else "other"  # bounded label values
            self.metrics.requests.labels(method, route, str(status)).inc()
            self.metrics.latency.labels(method, route).observe(time.perf_counter() - start)
