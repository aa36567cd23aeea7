"""``create_app(settings)``: the FastAPI app, its middleware, and its lifecycle.

Middleware, outermost first: metrics (every request is counted), the token gate (every
``/v1`` request when a token is set), body limits (while streaming), then FastAPI's routing
with problem+json error handlers. The lifespan holds the data folder's lock, removes the store files
no row refers to (what a kill left), starts the parse workers (in the background) and the job runner (which
recovers jobs the last stop interrupted) and queues demo seeding when it is enabled and not
yet done. Deadlines on the wire (slow clients) are the protocol's
(app/service/protocol.py, given to uvicorn by ``terrex serve``).
"""

from __future__ import annotations

import fcntl
import gc
import logging
import os
import sys
import threading
from contextlib import asynccontextmanager
from importlib.metadata import PackageNotFoundError, version
from pathlib import Path

from fastapi import FastAPI
from fastapi.openapi.utils import get_openapi
from starlette.concurrency import run_in_threadpool

from app.jobs import JobRunner, Jobs
from app.seed import ensure_seeded
from app.service import problems
from app.service.auth import AuthMiddleware, Gate, Sessions, needs_auth
from app.service.compute import Compute
from app.service.context import Context
from app.service.core import Core
from app.service.limits import BodyLimitMiddleware
from app.service.loop_watch import LoopWatch
from app.service.metrics import Metrics, MetricsMiddleware
from app.service.parse_pool import START_TIMEOUT_S, ParseLimits, ParsePool
from app.service.plan_answers import plan_caches
from app.service.plan_shortcut import PlanShortcut
from app.service.routes import costmaps, datasets, health, jobs, maps, models, plans, robots, session, ui
from app.service.schemas import CostmapIn, PlanIn
from app.service.scoring import Scorer
from app.service.settings import Settings
from app.service.work import WorkPool, lower_thread_priority
from app.store import Store
from costmodel.core.budget import max_cells, set_max_cells
from costmodel.core.errors import TerrexError

log = logging.getLogger("terrex.service")

DESCRIPTION = """Learned terrain costmaps for a heterogeneous robot team, transfer of terrain
experience between robots, and minimal-cost planning. Errors are RFC 9457 problem details
(`application/problem+json`); when the service has a token, every `/v1` request needs
`Authorization: Bearer <token>` or the session cookie `POST /v1/session` gives for it.
Guide: docs/api.md."""
# Seconds a client is asked to wait (Retry-After) when a pool is full: grid work takes
# milliseconds, an OMPL plan its time limit.
WORK_RETRY_AFTER_S = 1
OMPL_RETRY_AFTER_S = 10
GIL_SWITCH_S = 0.001
ROUTERS = (health, session, robots, models, datasets, maps, costmaps, plans, jobs, ui)  # as the API describes them


def _version() -> str:
    try:
        return version("terrex")
    except PackageNotFoundError:
        return "0"


class DataDirLock:
    """An exclusive lock on the data folder: two services on one folder would run (and
    recover) each other's jobs."""

    def __init__(self, store: Store) -> None:
        self.path = store.root / "service.lock"
        self._handle = None

    def acquire(self) -> None:
        handle = open(self.path, "a+")
        try:
            fcntl.flock(handle, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except BlockingIOError:
            handle.close()
            raise TerrexError(f"another Terrex service uses the data folder {self.path.parent}") from None
        handle.truncate(0)
        handle.write(str(os.getpid()))
        handle.flush()
        self._handle = handle

    def release(self) -> None:
        if self._handle is not None:
            self._handle.close()
            self._handle = None


def warm_routes(app: FastAPI) -> None:
    """Build what FastAPI builds on an included router's first request (its routes' validators
    and serialisers, ~200 ms on a loaded machine: a stall of the event loop during the first
    upload after a start). FastAPI has no public call for it; without ``effective_candidates``
    (another version) nothing is done."""
    pending = list(app.router.routes)
    while pending:
        build = getattr(pending.pop(), "effective_candidates", None)
        if callable(build):
            pending.extend(build())


def warm_up(context: Context, app: FastAPI, parse_up: threading.Event) -> None:
    """Load the compiled planner, the routes and the robots' default models before the first
    request needs them, and start the compute worker processes (in a thread: liveness answers
    at once), then freeze the objects alive so far; ended once the parse workers are up too
    (``parse_up``). Each step is one of ``context.warming`` (readiness says which are pending);
    a step that fails is logged and the next one runs. With ``TERREX_WARM_UP=0`` (settings'
    ``warm_up``) the planner's kernels and the default models are left to the first request that
    needs each (a service that plans rarely, or a short-lived one, starts on ~0.6-0.9 CPU-seconds
    less: docs/testing.md, round 15); the routes (a stall of the event loop otherwise, measured by
    the parse-limit tests' liveness) and the pools are made ready either way.

    Freezing moves the ~10⁵ objects of the imported libraries out of the garbage collector's
    reach: a full collection over them took ~150 ms, a pause of every request in flight."""

    def planner_kernels() -> None:
        from planner import warm_up as warm_planner

        warm_planner()

    def default_models() -> None:
        for robot in context.store.list_robots():
            if robot.default_model_resolved:
                context.scorer.model(context.store.resolve(robot.default_model_resolved))

    def parse_workers() -> None:
        if not parse_up.wait(START_TIMEOUT_S):
            raise TimeoutError(f"the parse workers were not up within {START_TIMEOUT_S:g} s")

    lower_thread_priority()  # (and the torch and numba thread pools it may start)
    warming = context.warming
    loads = (("planner", planner_kernels), ("default models", default_models))
    steps = (("routes", lambda: warm_routes(app)), *(loads if context.settings.warm_up else ()),
             ("compute workers", context.compute.start), ("garbage collector freeze", gc.freeze),
             ("parse workers", parse_workers))
    for name, step in steps:
        try:
            with warming.step(name):
                step()
        except Exception:  # a warm-up is an optimisation: the request that needs it will report
            log.exception("warm-up step %r failed", name)
    warming.done.set()


def described_order(routes: list) -> list:
    """``routes`` (the app's) in the API description's order: FastAPI's own routes, then the
    included routers as :data:`ROUTERS` lists them (an entry FastAPI does not mark with the router
    it includes keeps its place)."""
    position = {id(module.router): k for k, module in enumerate(ROUTERS)}
    return sorted(routes, key=lambda route: position.get(id(getattr(route, "original_router", None)), -1))


def _openapi(app: FastAPI, extra_schemas, open_metrics: bool) -> dict:
    """The generated schema plus the schemas only hand-read bodies use, and the security
    (bearer or session cookie) of the operations that need the token."""
    if app.openapi_schema is None:
        schema = get_openapi(title=app.title, version=app.version, description=app.description,
                             routes=described_order(app.routes))
        components = schema.setdefault("components", {})
        defs = components.setdefault("schemas", {})
        for model in extra_schemas:
            generated = model.model_json_schema(ref_template="#/components/schemas/{model}")
            defs.update(generated.pop("$defs", {}))
            defs.setdefault(model.__name__, generated)
        components["securitySchemes"] = {
            "bearer": {"type": "http", "scheme": "bearer", "description": "the token, when TERREX_API_TOKEN is set"},
            "session": {"type": "apiKey", "in": "cookie", "name": "terrex_session",
                        "description": "the cookie POST /v1/session gives for the token (writes also need "
                                       "the header X-Terrex-CSRF: 1)"}}
        for path, operations in schema.get("paths", {}).items():
            for method, operation in operations.items():
                if needs_auth(method.upper(), path, open_metrics):
                    operation["security"] = [{"bearer": []}, {"session": []}]
        app.openapi_schema = schema
    return app.openapi_schema


def create_app(settings: Settings | None = None) -> FastAPI:
    """The Terrex service over the store in ``settings.data_dir``."""
    settings = settings or Settings.from_env()
    if settings.max_cells is not None:
        set_max_cells(settings.max_cells)
    max_cells()  # reads TERREX_MAX_CELLS now: a malformed value stops the start, not a request
    store = Store(settings.data_dir, busy_timeout_s=settings.db_busy_timeout_s)
    job_records = Jobs(store)
    work = WorkPool("work", settings.work_threads, settings.work_queue, WORK_RETRY_AFTER_S)
    ompl = WorkPool("ompl", settings.ompl_processes, settings.ompl_queue, OMPL_RETRY_AFTER_S, processes=True)
    parse = ParsePool(settings.parse_processes, settings.parse_queue,
                      ParseLimits(cpu_s=settings.parse_cpu_s, timeout_s=settings.parse_timeout_s,
                                  memory_bytes=settings.parse_memory_mib << 20), WORK_RETRY_AFTER_S)
    scorer = Scorer(store, model_cache_size=settings.model_cache_size,
                    costmap_cache_bytes=settings.costmap_cache_bytes, png_cache_bytes=settings.png_cache_bytes)
    compute = Compute(Core(settings, store, scorer), work, settings.compute_processes, settings.work_queue,
                      WORK_RETRY_AFTER_S)
    pools = (work, ompl, parse) if compute.pool is None else (work, compute.pool, ompl, parse)
    context = Context(settings=settings, store=store, jobs=job_records, scorer=scorer,
                      metrics=Metrics(job_records.counts, pools),
                      gate=Gate(settings.api_token, Sessions(settings.session_ttl_s), settings.open_metrics),
                      work=work, ompl=ompl, parse=parse, compute=compute,
                      plan_caches=plan_caches(settings.field_cache_bytes, settings.grid_cache_bytes))
    lock = DataDirLock(store)

    @asynccontextmanager
    async def lifespan(app: FastAPI):
        lock.acquire()
        removed = store.remove_orphans()  # what a kill left: files without rows, temporary files
        if any(removed.values()):
            log.warning("removed files no row refers to: %s",
                        ", ".join(f"{n} in {folder}/" for folder, n in removed.items() if n))
        # A thread that wants the GIL asks for it after this long: the event loop waits at most
        # about that for one Python-bound work thread (5 ms by default; liveness under the mixed load
        # improved with 1 ms, bench/service.py, docs/api.md "Availability").
        sys.setswitchinterval(GIL_SWITCH_S)
        watch = LoopWatch(Path(settings.loop_watch_file)) if settings.loop_watch_file else None
        if watch is not None:
            watch.start()
        # the parse workers start meanwhile, not before the service answers: the forkserver they
        # come from first imports their readers and the compute workers' torch (seconds; an
        # upload that comes earlier waits for a worker)
        parse_up = threading.Event()
        parse.started_event(parse_up)
        await run_in_threadpool(gc.collect)  # (the first call imports anyio's thread machinery: not in a request)
        backend = None
        if settings.jobs != "local":  # train and transfer jobs on Ray (imported only then)
            from app.ray_jobs import job_backend

            backend = job_backend(settings.jobs, store)
        runner = JobRunner(store, concurrency=settings.job_concurrency, max_attempts=settings.job_max_attempts,
                           backend=backend)
        runner.start()
        context.runner = runner
        threading.Thread(target=warm_up, args=(context, app, parse_up), name="terrex-warm-up", daemon=True).start()
        if settings.seed:
            queued = ensure_seeded(store, job_records, settings.seed_config)
            if queued:
                log.info("seeding demo models: jobs %s", ", ".join(job.id for job in queued))
            runner.wake()
        try:
            yield
        finally:
            work.shutdown()
            compute.shutdown()
            ompl.shutdown()
            parse.shutdown()
            runner.stop()
            context.runner = None
            if backend is not None:
                backend.close()
            lock.release()
            if watch is not None:
                watch.stop()

    app = FastAPI(title="Terrex", version=_version(), description=DESCRIPTION, lifespan=lifespan)
    app.state.context = context
    problems.install(app)
    # The plans router first: FastAPI tries the included routers in order and each route's
    # pattern in turn, and a plan, the most frequent request, came after 35 other patterns
    # (docs/performance.md); paths do not overlap, so the order decides nothing else. The API
    # description keeps the order of ROUTERS.
    app.include_router(plans.router)
    for module in ROUTERS:
        if module is not plans:
            app.include_router(module.router)
    # innermost of the app's middleware: a plan in its common form skips FastAPI's routing
    app.add_middleware(PlanShortcut, route=next(route for route in plans.router.routes if getattr(route, "path", None) == plans.PATH),
                       handlers=app.exception_handlers)
    app.add_middleware(BodyLimitMiddleware, limits=settings.limits)
    app.add_middleware(AuthMiddleware, gate=context.gate)
    app.add_middleware(MetricsMiddleware, metrics=context.metrics)
    app.openapi = lambda: _openapi(app, (*maps.EXTRA_SCHEMAS, CostmapIn, PlanIn), settings.open_metrics)
    return app
