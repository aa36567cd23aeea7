"""CPU-bound work off the event loop, in bounded pools with bounded queues.

The event loop only parses requests and writes answers; scoring a map, planning, rendering a
PNG and publishing a parsed upload run in a :class:`WorkPool` (uploads are read in the parse
workers of app/service/parse_pool.py): a fixed number of workers and a
queue of fixed length. A request that finds both full is refused at once with
:class:`Overloaded` (503 + ``Retry-After``) instead of waiting without bound, and the health
routes never go through a pool, so liveness answers however busy the pools are. A request
whose client goes away while its work still waits in the queue is dropped before it runs.

Workers are threads where the costly parts release the GIL (the numba grid planners, the
store's reads), processes for scoring and renders (app/service/compute.py: h5py, the network's
Python around torch and matplotlib hold the GIL), and processes for OMPL plans: OMPL calls
its Python validity and cost callbacks for every motion and holds the GIL for each, and 45
such plans in threads made the event loop wait for the GIL (measured in docs/performance.md). The processes run at a lower
CPU priority (``nice`` +5; ``TERREX_WORKER_NICE``), so that the service's own process keeps its share of the CPU, and so
do the threads (a nice value per thread, Linux): the event loop's thread keeps the CPU first.
"""

from __future__ import annotations

import asyncio
import multiprocessing
import os
import threading
import time
from collections.abc import Callable
from concurrent.futures import Executor, Future, ProcessPoolExecutor, ThreadPoolExecutor
from concurrent.futures.process import BrokenProcessPool
from typing import TypeVar

from starlette.requests import ClientDisconnect, Request

from app.service.env_values import env_value

T = TypeVar("T")
NICE_VARIABLE = "TERREX_WORKER_NICE"
DEFAULT_WORKER_NICE = 5  # CPU priority of the work threads and worker processes below the service's


def worker_nice() -> int:
    """How many nice levels below the service's own process its work threads and worker
    processes run: ``TERREX_WORKER_NICE`` (an integer, 0 or more; :data:`DEFAULT_WORKER_NICE` when
    unset). Read where each thread or worker lowers itself (a worker inherits the service's
    environment); a malformed value is a TerrexError, which the service's settings raise at its start.
    0 puts the work beside the event loop: only for a service that is not measured for liveness
    under load, such as a test suite's servers beside busy cores (docs/testing.md)."""
    return env_value(NICE_VARIABLE, os.environ.get(NICE_VARIABLE), int, 0, DEFAULT_WORKER_NICE)


def init_worker_process(name: str | None = None) -> None:
    """In each worker process: a lower priority, and an exit once the process that started it
    is gone, however it ended (a killed service's workers would otherwise wait for work
    forever): the service, or for a forkserver's child the forkserver, which ends with the
    service. ``name``: the process's name as ``ps`` and ``top`` show it (Linux, 15 bytes)."""
    parent = os.getppid()
    os.nice(worker_nice())
    if name is not None:
        name_process(name)

    def watch() -> None:
        while os.getppid() == parent:
            time.sleep(1.0)
        os._exit(0)

    threading.Thread(target=watch, name="terrex-parent-watch", daemon=True).start()


def name_process(name: str) -> None:
    """Set the calling process's name (``/proc/PID/comm``; Linux's ``prctl(PR_SET_NAME)``,
    elsewhere nothing)."""
    try:
        import ctypes

        ctypes.CDLL(None).prctl(15, name.encode()[:15], 0, 0, 0)  # 15: PR_SET_NAME
    except (OSError, AttributeError):
        pass


def lower_thread_priority() -> None:
    """Lower the calling thread's CPU priority by :func:`worker_nice` levels (Linux: a nice value per
    thread, inherited by the threads it starts, torch's and numba's pools among them): the
    service's own work threads then yield the CPU to its event loop."""
    thread = threading.get_native_id()
    try:
        os.setpriority(os.PRIO_PROCESS, thread, os.getpriority(os.PRIO_PROCESS, thread) + worker_nice())
    except (AttributeError, OSError):  # (not Linux: the process's priority is shared by its threads)
        pass


class Overloaded(Exception):
    """A pool's threads and queue are full (the service answers 503 with ``Retry-After``)."""

    def __init__(self, pool: str, capacity: int, retry_after_s: int) -> None:
        super().__init__(f"the service is busy: all {capacity} places of its {pool} pool are taken; "
                         f"retry in {retry_after_s} s")
        self.retry_after_s = retry_after_s


class WorkerLost(Exception):
    """A worker process died during a task (the service answers 503: a fresh one takes over)."""

    retry_after_s = 1

    def __init__(self, pool: str) -> None:
        super().__init__(f"a worker process of the {pool} pool died during this request; a new one has "
                         "started, retry")


class WorkPool:
    """``workers`` worker threads (or processes, started on demand) and up to ``queue``
    waiting tasks; more are refused. A process pool's tasks must be picklable; each of its
    processes (``start_method``: spawned, or forked from the forkserver) runs
    ``initializer(*initargs)`` first (default: :func:`init_worker_process`)."""

    def __init__(self, name: str, workers: int, queue: int, retry_after_s: int, *, processes: bool = False,
                 start_method: str = "spawn", initializer: Callable[..., None] = init_worker_process,
                 initargs: tuple = ()) -> None:
        self.name = name
        self.workers = workers
        self.capacity = workers + queue
        self.retry_after_s = retry_after_s
        self.processes = processes
        self._start_method = start_method
        self._initializer = initializer
        self._initargs = initargs
        self._executor = self._new_executor()
        self._lock = threading.Lock()
        self._in_flight = 0  # submitted and not yet finished (running or waiting)
        self.refused = 0

    def _new_executor(self) -> Executor:
        if self.processes:  # spawned or from the forkserver, never forked from the service: it has threads
            return ProcessPoolExecutor(self.workers, mp_context=multiprocessing.get_context(self._start_method),
                                       initializer=self._initializer, initargs=self._initargs)
        return ThreadPoolExecutor(self.workers, thread_name_prefix=f"terrex-{self.name}",
                                  initializer=lower_thread_priority)

    def replace(self, broken: Executor) -> None:
        """After a worker process died, the executor refuses all work: a new one takes over
        (``broken``: the executor a task went to, :meth:`submit`'s second value)."""
        with self._lock:
            if self._executor is broken:
                self._executor = self._new_executor()
        broken.shutdown(wait=False, cancel_futures=True)

    @property
    def in_flight(self) -> int:
        return self._in_flight

    def _done(self, _: Future) -> None:
        with self._lock:
            self._in_flight -= 1

    def submit(self, fn: Callable[..., T], *args, **kwargs) -> tuple[Future, Executor]:
        """Queue ``fn(*args, **kwargs)``: (its future, the executor it went to);
        :class:`Overloaded` when the pool is full."""
        with self._lock:
            if self._in_flight >= self.capacity:
                self.refused += 1
                raise Overloaded(self.name, self.capacity, self.retry_after_s)
            self._in_flight += 1
        executor = self._executor
        try:
            try:
                future = executor.submit(fn, *args, **kwargs)
            except BrokenProcessPool:
                self.replace(executor)
                executor = self._executor
                future = executor.submit(fn, *args, **kwargs)
        except BaseException:
            with self._lock:
                self._in_flight -= 1
            raise
        future.add_done_callback(self._done)
        return future, executor

    async def run(self, request: Request | None, fn: Callable[..., T], *args, **kwargs) -> T:
        """``fn(*args, **kwargs)`` in the pool, awaited. With ``request`` (whose body has been
        read), a client that disconnects first cancels the work if it has not started yet
        and ends the request (:class:`starlette.requests.ClientDisconnect`)."""
        if self.processes:  # a submit may start a worker process: tens of ms, not on the event loop
            future, executor = await asyncio.to_thread(self.submit, fn, *args, **kwargs)
        else:
            future, executor = self.submit(fn, *args, **kwargs)
        work = asyncio.wrap_future(future)
        # A task that found a free worker has started: a disconnect could no longer cancel it,
        # so it is not watched for (the watch is a task, a wait and a cancel on the loop per request).
        if request is not None and self._in_flight > self.workers:
            gone = asyncio.ensure_future(disconnected(request))
            try:
                await asyncio.wait((work, gone), return_when=asyncio.FIRST_COMPLETED)
            finally:
                if not gone.done():
                    gone.cancel()
            if not work.done():
                work.cancel()  # not started: never runs; started: runs out, its result unused
                raise ClientDisconnect()
        try:
            return await work
        except BrokenProcessPool:
            self.replace(executor)
            raise WorkerLost(self.name) from None

    def shutdown(self) -> None:
        """Drop waiting tasks; running threads finish, worker processes are stopped."""
        processes = list((getattr(self._executor, "_processes", None) or {}).values())
        self._executor.shutdown(wait=False, cancel_futures=True)
        for process in processes:  # (no public way before Python 3.14's terminate_workers)
            process.terminate()
        for process in processes:  # gone before the service is
            process.join(5)


async def disconnected(request: Request) -> None:
    """Returns when the client has gone (the body must already be read)."""
    while (await request.receive())["type"] != "http.disconnect":
        pass
