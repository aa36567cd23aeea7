"""Service settings: data folder, seeding, token, limits, pools, timeouts, job workers.

Every field has a default here and (most) an environment variable, read by
:meth:`Settings.from_env`; docs/api.md "Configuration" lists them all.
"""

from __future__ import annotations

import dataclasses
import os
from dataclasses import dataclass, field
from pathlib import Path

from app.seed import SeedConfig
from app.service.env_values import env_value
from app.service.work import worker_nice
from costmodel.core.errors import TerrexError

MIB = 1 << 20
EVENT_LOOPS = ("auto", "uvloop", "asyncio")
# A 4096 x 4096 map of 3 float32 layers, base64-encoded in JSON (4/3 of its bytes), plus
# room for the JSON or HDF5 around it.
MAP_BYTES = 4096 * 4096 * 3 * 4 * 4 // 3 + MIB


@dataclass(frozen=True)
class BodyLimits:
    """Largest request bodies in bytes, per kind of route (enforced while the body streams)."""

    maps: int = MAP_BYTES      # POST /v1/maps, and inline maps in /v1/costmaps and /v1/plans
    models: int = 50 * MIB     # POST /v1/models/{name}/versions
    datasets: int = 500 * MIB  # POST /v1/datasets
    other: int = 1 * MIB       # every other request


@dataclass(frozen=True)
class Settings:
    """Everything the service is configured with. ``api_token`` None: no request needs a token."""

    data_dir: Path = Path(".terrex")
    seed: bool = True
    seed_config: SeedConfig = field(default_factory=SeedConfig)
    api_token: str | None = None
    open_metrics: bool = False          # /metrics without the token
    session_ttl_s: float = 12 * 3600.0  # a login cookie's life (absolute, not sliding)
    limits: BodyLimits = field(default_factory=BodyLimits)
    max_cells: int | None = None        # cell budget; None: costmodel.core.budget's (TERREX_MAX_CELLS)
    json_max_values: int = 1 << 22      # JSON values (numbers, nulls, ...) in one map body
    job_concurrency: int = 1
    job_max_attempts: int = 3
    max_queued_jobs: int = 32           # POST /v1/jobs past this many queued: 429
    max_job_datasets: int = 256         # dataset ids in one job (datasets + val_datasets)
    max_sse_streams: int = 64           # concurrent /v1/jobs/{id}/events streams
    work_threads: int = 4               # CPU-bound work: costmaps, grid plans, renders, imports
    work_queue: int = 64                # ... waiting for a thread, past which: 503
    compute_processes: int = 2          # scoring and PNG renders in processes (0: in the work threads)
    ompl_processes: int = 4             # OMPL plans (anytime: each runs its whole time_limit)
    ompl_queue: int = 32
    parse_processes: int = 2            # uploads read in worker processes (app/service/parse_pool.py)
    parse_queue: int = 16               # ... waiting for a worker, past which: 503
    parse_cpu_s: float = 30.0           # CPU seconds one upload's parse may take (then 413)
    parse_timeout_s: float = 60.0       # seconds of wall-clock time (then 413)
    parse_memory_mib: int = 2048        # address space a parse may take beyond the worker's own (then 413)
    db_busy_timeout_s: float = 3.0      # a write waits this long for another's lock, then 503
    header_timeout_s: float = 10.0      # a request's headers must arrive within this
    body_timeout_s: float = 10.0        # a body must bring body_min_bytes per window of this
    body_min_bytes: int = 8192
    jobs: str = "local"        # where train/transfer jobs run: local | ray | ray:ADDRESS (app.ray_jobs)
    model_cache_size: int = 8
    costmap_cache_bytes: int = 512 * MIB
    png_cache_bytes: int = 64 * MIB
    field_cache_bytes: int = 256 * MIB  # grid plans' cost-to-go fields by goal (0: none, each plan searches)
    grid_cache_bytes: int = 128 * MIB   # costmaps prepared for grid plans (0: none, each plan prepares)
    event_loop: str = "auto"            # uvicorn's: auto (uvloop where installed), uvloop or asyncio
    loop_watch_file: str | None = None  # diagnosis: what delays the event loop, written here at shutdown
    server_timing: bool = False         # diagnosis: a plan's spans in a Server-Timing header
    live_on_wire: bool = True           # terrex serve answers GET /v2/health/live in its HTTP protocol (0: the app)
    warm_up: bool = True                # load the planner's kernels and the default models at start (0: on first use)

    @classmethod
    def from_env(cls, **overrides) -> "Settings":
        """Settings from the environment variables of :data:`ENV` (docs/api.md), then
        ``overrides``; a malformed value is a clear error."""
        env = os.environ
        seed_config = SeedConfig(
            runs=env_value("TERREX_SEED_RUNS", env.get("TERREX_SEED_RUNS"), int, 1, SeedConfig.runs),
            epochs=env_value("TERREX_SEED_EPOCHS", env.get("TERREX_SEED_EPOCHS"), int, 1, SeedConfig.epochs))
        values: dict = {"seed_config": seed_config}
        defaults = {f.name: f.default for f in dataclasses.fields(cls)}
        for name, (variable, kind, minimum) in ENV.items():
            values[name] = env_value(variable, env.get(variable), kind, minimum, defaults[name])
        settings = cls(**{**values, **overrides})
        worker_nice()  # read by each work thread and worker as it starts: a malformed value stops the start
        if settings.event_loop not in EVENT_LOOPS:
            raise TerrexError(f"TERREX_EVENT_LOOP must be one of {', '.join(EVENT_LOOPS)}, got {settings.event_loop!r}")
        return settings


# field → (environment variable, type, smallest value)
ENV: dict[str, tuple[str, type, float]] = {
    "api_token": ("TERREX_API_TOKEN", str, 0),
    "jobs": ("TERREX_JOBS", str, 0),
    "open_metrics": ("TERREX_OPEN_METRICS", bool, 0),
    "session_ttl_s": ("TERREX_SESSION_TTL_S", float, 1),
    "json_max_values": ("TERREX_JSON_MAX_VALUES", int, 1),
    "job_concurrency": ("TERREX_JOB_CONCURRENCY", int, 1),
    "max_queued_jobs": ("TERREX_MAX_QUEUED_JOBS", int, 1),
    "max_job_datasets": ("TERREX_MAX_JOB_DATASETS", int, 1),
    "max_sse_streams": ("TERREX_MAX_SSE_STREAMS", int, 1),
    "work_threads": ("TERREX_WORK_THREADS", int, 1),
    "work_queue": ("TERREX_WORK_QUEUE", int, 0),
    "compute_processes": ("TERREX_COMPUTE_PROCESSES", int, 0),
    "ompl_processes": ("TERREX_OMPL_PROCESSES", int, 1),
    "ompl_queue": ("TERREX_OMPL_QUEUE", int, 0),
    "parse_processes": ("TERREX_PARSE_PROCESSES", int, 1),
    "parse_queue": ("TERREX_PARSE_QUEUE", int, 0),
    "parse_cpu_s": ("TERREX_PARSE_CPU_S", float, 1),
    "parse_timeout_s": ("TERREX_PARSE_TIMEOUT_S", float, 1),
    "parse_memory_mib": ("TERREX_PARSE_MEMORY_MIB", int, 64),
    "db_busy_timeout_s": ("TERREX_DB_BUSY_TIMEOUT_S", float, 0.01),
    "header_timeout_s": ("TERREX_HEADER_TIMEOUT_S", float, 0.1),
    "body_timeout_s": ("TERREX_BODY_TIMEOUT_S", float, 0.1),
    "body_min_bytes": ("TERREX_BODY_MIN_BYTES", int, 1),
    "png_cache_bytes": ("TERREX_PNG_CACHE_BYTES", int, 0),
    "field_cache_bytes": ("TERREX_FIELD_CACHE_BYTES", int, 0),
    "grid_cache_bytes": ("TERREX_GRID_CACHE_BYTES", int, 0),
    "event_loop": ("TERREX_EVENT_LOOP", str, 0),
    "loop_watch_file": ("TERREX_LOOP_WATCH_FILE", str, 0),
    "server_timing": ("TERREX_SERVER_TIMING", bool, 0),
    "live_on_wire": ("TERREX_LIVE_ON_WIRE", bool, 0),
    "warm_up": ("TERREX_WARM_UP", bool, 0),
}
