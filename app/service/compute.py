"""Scoring maps and drawing costmap PNGs in worker processes, so that the service's own process
holds the GIL for little more than its event loop.

Scoring a map (its HDF5 read, where h5py holds the GIL; the CNN's Python between torch's
kernels; the layers' writes) and matplotlib's renders hold the GIL for much of their time: in the
service's work threads they made its event loop wait for it (docs/performance.md, "Liveness
under mixed load"). :class:`Compute` runs them in a :class:`~app.service.work.WorkPool` of
``TERREX_COMPUTE_PROCESSES`` processes (2; 0: in the work pool's threads instead) forked from
multiprocessing's forkserver, which imported torch and the scoring modules once (:data:`PRELOAD`), each
with a :class:`~app.service.core.Core` of its own: a Store over the service's data folder and
a Scorer (models and maps cached per process; costmaps and maps are content-addressed and model
versions never reused, so nothing a worker caches goes stale). A task is a function of this
module, ``task(core, *args)``, with small arguments (a validated request, a record) and small
results (a costmap's JSON description, PNG bytes). Its errors cross as raised, so they become
the same problem details as from a thread; a worker that dies is replaced (503 ``worker-lost``).
"""

from __future__ import annotations

import gc
import importlib
import logging
import pickle
from collections.abc import Callable
from concurrent.futures import CancelledError
from concurrent.futures.process import BrokenProcessPool
from typing import TypeVar

from starlette.requests import Request

from app.service.core import Core
from app.service.schemas import CostmapIn
from app.service.settings import Settings
from app.service.work import WorkPool, init_worker_process
from app.store import CostmapRecord
from costmodel.core.processes import preload_in_forkserver

T = TypeVar("T")
log = logging.getLogger("terrex.service")
# A pool whose worker died while warming up (killed, or its initializer failed: the executor then
# refuses all work and ends its other workers) is replaced and warmed again, this many times in all:
# a service must not wait for its first request to find out it has no workers.
START_TRIES = 3
# A worker's in-memory arrays and maps: what it scored last. The service's own cache holds what
# plans read; a worker re-reads a costmap only to draw it.
WORKER_CACHE_BYTES = 64 << 20
# What the forkserver imports once for every worker it forks (torch among it: ~2 s quiet, tens of
# seconds beside busy loops, and ~150 MB of pages the workers then share instead of each
# importing its own): a worker is ready in ~0.1 s, and one that died is replaced as fast.
PRELOAD = ("app.service.compute", "app.service.workflows.costmaps", "costmodel.model.costmaps",
           "costmodel.model.cost_model", "costmodel.model.dense")
PROCESS_NAME = "terrex-compute"  # a worker's name in ps and top (/proc/PID/comm)
_core: Core | None = None  # a worker process's own (init_worker)


def init_worker(settings: Settings) -> None:
    """In each worker process: the pools' defaults (``nice``, an exit with the service), then
    its own store and scorer."""
    global _core
    from app.service.scoring import Scorer
    from app.store import Store
    from costmodel.core.budget import set_max_cells

    init_worker_process(PROCESS_NAME)
    if settings.max_cells is not None:
        set_max_cells(settings.max_cells)
    store = Store(settings.data_dir, busy_timeout_s=settings.db_busy_timeout_s, seed_robots=False)
    _core = Core(settings, store, Scorer(store, model_cache_size=settings.model_cache_size,
                                         costmap_cache_bytes=WORKER_CACHE_BYTES,
                                         png_cache_bytes=settings.png_cache_bytes))


def _in_worker(task: Callable[..., T], *args) -> T:
    """``task(core, *args)`` in a worker. An error that would not rebuild in the service becomes
    a RuntimeError with its text: the executor could not deliver it, and would break."""
    assert _core is not None, "a compute task outside a compute worker"
    try:
        return task(_core, *args)
    except Exception as exc:
        try:
            pickle.loads(pickle.dumps(exc))
        except Exception:  # noqa: BLE001 - any failure to rebuild
            raise RuntimeError(f"{type(exc).__name__}: {exc}") from None
        raise


# --- the tasks --------------------------------------------------------------------------------

def costmap(core: Core, request: CostmapIn) -> dict:
    """``POST /v1/costmaps``: the (validated) request's map scored (or found cached), as its JSON
    description."""
    from app.service.workflows import costmaps as workflow

    map_id = workflow.map_id_of(core, request.map_id, request.map)
    info, cached = workflow.costmap_for(core, map_id, workflow.scoring_ref(core, request.robot, request.model),
                                        resample_back=request.resample_back, heading=request.heading)
    return workflow.describe(core, info, cached, request.heading).model_dump(mode="json")


def png(core: Core, info: CostmapRecord, layer: str, heading: str | int) -> tuple[bytes, bool]:
    """A costmap's PNG (:meth:`app.service.scoring.Scorer.png`): (bytes, whether drawn now)."""
    from app.service.workflows.costmaps import costmap_grid

    return core.scorer.png(info, costmap_grid(core, info), layer, heading)


def warm(core: Core) -> None:
    """Import what scoring needs (torch among it: already there when forked from the
    forkserver) and load the robots' default models: a worker's first costmap then scores at
    once, and a model uploaded later loads in milliseconds. Then freeze the objects alive so
    far, as the service does (a full garbage collection over the libraries' ~10⁵ objects pauses
    a task for ~150 ms)."""
    for module in PRELOAD:
        importlib.import_module(module)
    for robot in core.store.list_robots():
        if robot.default_model_resolved:
            core.scorer.model(core.store.resolve(robot.default_model_resolved))
    gc.freeze()


# --- the service's side -----------------------------------------------------------------------

class Compute:
    """Where the tasks above run: ``processes`` worker processes with up to ``queue`` tasks
    waiting (more: 503), or with ``processes`` 0 the service's ``threads`` pool on its own core."""

    def __init__(self, core: Core, threads: WorkPool, processes: int, queue: int, retry_after_s: int) -> None:
        self.core = core
        self.threads = threads
        self.pool = None
        self._stopped = False
        if processes:
            preload_in_forkserver(PRELOAD)
            self.pool = WorkPool("compute", processes, queue, retry_after_s, processes=True, start_method="forkserver",
                                 initializer=init_worker, initargs=(core.settings,))

    async def run(self, request: Request | None, task: Callable[..., T], *args) -> T:
        """``task(core, *args)``, awaited (:meth:`app.service.work.WorkPool.run`)."""
        if self.pool is None:
            return await self.threads.run(request, task, self.core, *args)
        return await self.pool.run(request, _in_worker, task, *args)

    def start(self) -> None:
        """Start every worker process now, each loading the default models (blocks until
        they are up: call it from a thread). A pool that broke meanwhile is replaced and
        warmed again, up to :data:`START_TRIES` tries (then a RuntimeError)."""
        if self.pool is None:
            return
        for attempt in range(1, START_TRIES + 1):
            submitted = [self.pool.submit(_in_worker, warm) for _ in range(self.pool.workers)]
            try:
                for future, _ in submitted:
                    future.result()
                return
            except CancelledError:  # the service stopped meanwhile
                return
            except BrokenProcessPool as broken:
                if self._stopped:
                    return
                log.warning("compute workers' warm-up, try %d of %d: %s", attempt, START_TRIES, broken)
                self.pool.replace(submitted[0][1])
        raise RuntimeError(f"the compute workers did not start in {START_TRIES} tries (the log says why)")

    def shutdown(self) -> None:
        self._stopped = True
        if self.pool is not None:
            self.pool.shutdown()
