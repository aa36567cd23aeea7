"""CPU-bound work off the event loop, in bounded pools with bounded queues.

The event loop only parses requests and writes answers; scoring a map, planning, rendering a
PNG and reading an uploaded map run in a :class:`WorkPool`: a fixed number of threads and a
queue of fixed length. A request that finds both full is refused at once with
:class:`Overloaded` (503 + ``Retry-After``) instead of waiting without bound, and the health
routes never go through a pool, so liveness answers however busy the pools are.

Threads are enough: the costly parts release the GIL (numba planners with ``nogil``, torch,
OMPL between its Python callbacks; measured in docs/performance.md). A request whose client
goes away while its work still waits in the queue is dropped before it runs.
"""

from __future__ import annotations

import asyncio
import threading
from collections.abc import Callable
from concurrent.futures import Future, ThreadPoolExecutor
from typing import TypeVar

from starlette.requests import ClientDisconnect, Request

T = TypeVar("T")


class Overloaded(Exception):
    """A pool's threads and queue are full (the service answers 503 with ``Retry-After``)."""

    def __init__(self, pool: str, capacity: int, retry_after_s: int) -> None:
        super().__init__(f"the service is busy: all {capacity} places of its {pool} pool are taken; "
                         f"retry in {retry_after_s} s")
        self.retry_after_s = retry_after_s


class WorkPool:
    """``threads`` worker threads and up to ``queue`` waiting tasks; more are refused."""

    def __init__(self, name: str, threads: int, queue: int, retry_after_s: int) -> None:
        self.name = name
        self.threads = threads
        self.capacity = threads + queue
        self.retry_after_s = retry_after_s
        self._executor = ThreadPoolExecutor(threads, thread_name_prefix=f"terrex-{name}")
        self._lock = threading.Lock()
        self._in_flight = 0  # submitted and not yet finished (running or waiting)
        self.refused = 0

    @property
    def in_flight(self) -> int:
        return self._in_flight

    def _done(self, _: Future) -> None:
        with self._lock:
            self._in_flight -= 1

    def submit(self, fn: Callable[..., T], *args, **kwargs) -> Future:
        """Queue ``fn(*args, **kwargs)``; :class:`Overloaded` when the pool is full."""
        with self._lock:
            if self._in_flight >= self.capacity:
                self.refused += 1
                raise Overloaded(self.name, self.capacity, self.retry_after_s)
            self._in_flight += 1
        try:
            future = self._executor.submit(fn, *args, **kwargs)
        except BaseException:
            with self._lock:
                self._in_flight -= 1
            raise
        future.add_done_callback(self._done)
        return future

    async def run(self, request: Request | None, fn: Callable[..., T], *args, **kwargs) -> T:
        """``fn(*args, **kwargs)`` in the pool, awaited. With ``request`` (whose body has been
        read), a client that disconnects first cancels the work if it has not started yet
        and ends the request (:class:`starlette.requests.ClientDisconnect`)."""
        work = asyncio.wrap_future(self.submit(fn, *args, **kwargs))
        if request is None:
            return await work
        gone = asyncio.ensure_future(_disconnected(request))
        try:
            await asyncio.wait((work, gone), return_when=asyncio.FIRST_COMPLETED)
        finally:
            if not gone.done():
                gone.cancel()
        if not work.done():
            work.cancel()  # not started: never runs; started: runs out, its result unused
            raise ClientDisconnect()
        return work.result()

    def shutdown(self) -> None:
        """Drop waiting tasks; running ones finish."""
        self._executor.shutdown(wait=False, cancel_futures=True)


async def _disconnected(request: Request) -> None:
    """Returns when the client has gone (the body must already be read)."""
    while (await request.receive())["type"] != "http.disconnect":
        pass
