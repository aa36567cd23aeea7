"""Untrusted files opened in worker processes, each within a CPU-time and an address-space limit.

Whatever a parser does with an upload (rosbags' definition parser on 200 000 fields, a decoder
on a bomb, a libhdf5 crash on a corrupt file), it does it in a :class:`ParsePool` worker: the
service's event loop and its memory never see it. Each worker is a process forked from
multiprocessing's forkserver (which imported the readers once: a worker is ready in tens of
milliseconds) that runs one task at a time under ``resource.setrlimit`` limits it sets itself:

* ``RLIMIT_CPU``: before each task, the CPU time used so far plus ``cpu_s``; past it the kernel
  stops the worker with SIGXCPU;
* ``RLIMIT_AS``: the address space after its imports plus ``memory_bytes``; past it allocations
  fail (MemoryError);
* ``RLIMIT_CORE`` 0, and a lower CPU priority (``nice`` +5, ``TERREX_WORKER_NICE``).

The service adds a wall-clock deadline (``timeout_s``: a worker that has not answered by then
is killed) and kills the worker of a client that went away. A worker that died, was killed, or
grew by more than ``keep_bytes`` during a task is replaced, so no input keeps memory. The
outcome becomes an error naming the input: over a limit a :class:`OverParseLimit` (413), a
crash a ``FormatError`` (422). A request that finds every worker busy and ``queue`` requests
waiting is refused at once (:class:`app.service.work.Overloaded`, 503).

Tasks are module-level functions (pickled by reference) whose arguments and results are small:
paths of files in the store's ``tmp/`` and descriptions, never a map.
"""

from __future__ import annotations

import asyncio
import logging
import multiprocessing
import os
import resource
import signal
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass
from multiprocessing.connection import Connection
from typing import Any

from starlette.requests import ClientDisconnect, Request

from app.service.work import Overloaded, disconnected, worker_nice
from costmodel.core import budget
from costmodel.core.budget import BudgetError
from costmodel.core.errors import FormatError
from costmodel.core.processes import preload_in_forkserver

log = logging.getLogger("terrex.service")
MIB = 1 << 20
MAX_MESSAGE = 4000  # characters of an error message sent back (an exception may quote its input)
START_TIMEOUT_S = 120.0  # a worker's start (imports) on a loaded machine; a task waits as long for one
RESTART_DELAY_S = 0.5  # after a worker that did not start, while tasks wait: the next start
# what a worker imports before it is ready: the readers of every upload format
PRELOAD = ("app.service.parse_tasks", "costmodel.io.importers", "costmodel.ros.bags.reader", "rosbags.highlevel",
           "PIL.PngImagePlugin", "skimage.color")


class OverParseLimit(BudgetError):
    """A parse that passed a worker's CPU time, memory or wall-clock limit (413)."""


@dataclass(frozen=True)
class ParseLimits:
    """What one task of a worker may take (docs/api.md, "Configuration")."""

    cpu_s: float = 30.0               # CPU seconds (TERREX_PARSE_CPU_S)
    timeout_s: float = 60.0           # seconds of wall-clock time (TERREX_PARSE_TIMEOUT_S)
    memory_bytes: int = 2048 * MIB    # address space beyond the worker's own (TERREX_PARSE_MEMORY_MIB)
    keep_bytes: int = 256 * MIB       # resident growth past which a worker is replaced after its task


# --- the worker process ----------------------------------------------------------------------

def _rss_bytes() -> int:
    with open("/proc/self/statm") as handle:
        return int(handle.read().split()[1]) * os.sysconf("SC_PAGE_SIZE")


def _address_space_bytes() -> int:
    with open("/proc/self/statm") as handle:
        return int(handle.read().split()[0]) * os.sysconf("SC_PAGE_SIZE")


def _exit_with_parent(parent: int) -> None:
    """End this worker when the service that started it is gone (also mid-task)."""
    while os.getppid() == parent:
        time.sleep(1.0)
    os._exit(0)


def _sendable(exc: BaseException) -> BaseException:
    """``exc`` as the service can receive it: its type when it pickles, its message bounded."""
    import pickle

    text = str(exc)
    if len(text) > MAX_MESSAGE:
        text = text[:MAX_MESSAGE] + "..."
    try:
        rebuilt = type(exc)(text)
        pickle.dumps(rebuilt)
        return rebuilt
    except Exception:  # noqa: BLE001 - an exception type that does not rebuild from its message
        return RuntimeError(f"{type(exc).__name__}: {text}")


def _serve(conn: Connection, limits: ParseLimits, cells: int, poses: int) -> None:
    """A worker's life: limits, imports, then one task after the other until the pipe closes."""
    import importlib

    threading.Thread(target=_exit_with_parent, args=(os.getppid(),), daemon=True).start()
    os.nice(worker_nice())
    resource.setrlimit(resource.RLIMIT_CORE, (0, 0))
    budget.set_max_cells(cells)
    budget.set_max_poses(poses)
    for module in PRELOAD:  # (already there when forked from the forkserver)
        importlib.import_module(module)
    room = _address_space_bytes() + limits.memory_bytes
    resource.setrlimit(resource.RLIMIT_AS, (room, room))
    base = _rss_bytes()
    conn.send(("ready", None, False))
    while True:
        try:
            fn, args = conn.recv()
        except (EOFError, OSError):
            return
        used = resource.getrusage(resource.RUSAGE_SELF)
        cpu = int(used.ru_utime + used.ru_stime + limits.cpu_s) + 1
        resource.setrlimit(resource.RLIMIT_CPU, (cpu, resource.RLIM_INFINITY))
        try:
            kind, value = "ok", fn(*args)
        except MemoryError:
            kind, value = "memory", None
        except Exception as exc:  # noqa: BLE001 - every error goes back to the service, which judges it
            kind, value = "error", _sendable(exc)
        # what a task kept goes with the process: the pool starts a fresh one
        leaving = kind == "memory" or _rss_bytes() - base > limits.keep_bytes
        conn.send((kind, value, leaving))
        if leaving:
            return


# --- the service's side ----------------------------------------------------------------------

class _Worker:
    """One worker process and the service's end of its pipe."""

    def __init__(self, limits: ParseLimits) -> None:
        # Forked from the forkserver, which imported PRELOAD once (ParsePool: a replacement is
        # ready in tens of ms); never from the service, which has threads.
        context = multiprocessing.get_context("forkserver")
        self.conn, child = context.Pipe()
        self.process = context.Process(target=_serve, args=(child, limits, budget.max_cells(), budget.max_poses()),
                                       name="terrex-parse", daemon=True)
        self.process.start()
        child.close()

    def kill(self) -> None:
        if self.process.is_alive():
            self.process.kill()

    def close(self) -> None:
        self.conn.close()
        self.process.join(5)


class ParsePool:
    """``processes`` workers (started on demand, kept warm) and up to ``queue`` waiting tasks."""

    def __init__(self, processes: int, queue: int, limits: ParseLimits, retry_after_s: int = 1) -> None:
        preload_in_forkserver(PRELOAD)
        self.name = "parse"
        self.processes = processes
        self.capacity = processes + queue
        self.limits = limits
        self.retry_after_s = retry_after_s
        self.refused = 0
        self.in_flight = 0
        self._idle: asyncio.Queue[_Worker] | None = None
        self._workers: set[_Worker] = set()
        self._starting = 0
        self._starts: set[asyncio.Task] = set()  # (held: the event loop keeps only weak references to tasks)
        self._closed = False

    def _queue(self) -> asyncio.Queue[_Worker]:
        if self._idle is None:
            self._idle = asyncio.Queue()
        return self._idle

    def start(self) -> list[asyncio.Task]:
        """Start the missing workers in the background; returns their start tasks."""
        tasks = []
        for _ in range(self.processes - len(self._workers) - self._starting):
            self._starting += 1
            task = asyncio.get_running_loop().create_task(self._add_worker())
            self._starts.add(task)
            task.add_done_callback(self._starts.discard)
            tasks.append(task)
        return tasks

    def started_event(self, event: threading.Event) -> None:
        """Start the workers in the background; ``event`` is set once they are ready (or failed
        to start)."""
        tasks = self.start()
        if tasks:
            asyncio.gather(*tasks).add_done_callback(lambda _: event.set())
        else:
            event.set()

    async def _add_worker(self) -> None:
        started = False
        try:
            worker = await asyncio.to_thread(_Worker, self.limits)  # a spawn takes tens of ms
            ready = await self._answer(worker, START_TIMEOUT_S)
            if ready[0] != "ready" or self._closed:
                worker.kill()
                await asyncio.to_thread(worker.close)
                return
            self._workers.add(worker)
            self._queue().put_nowait(worker)
            started = True
        except Exception:  # a worker that cannot start: the next task starts another
            log.exception("a parse worker did not start")
        finally:
            self._starting -= 1
            if not started and self.in_flight and not self._closed:
                # tasks wait for a worker (a worker killed while it started): another, a moment
                # later (not at once: a worker that can never start would otherwise loop)
                asyncio.get_running_loop().call_later(RESTART_DELAY_S, self._restart)

    def _restart(self) -> None:
        if not self._closed:
            self.start()

    async def run(self, request: Request | None, fn: Callable[..., Any], *args: Any, what: str) -> Any:
        """``fn(*args)`` in a worker, awaited; errors name ``what`` (the input). With ``request``,
        a client that leaves kills the worker (:class:`ClientDisconnect`)."""
        if self.in_flight >= self.capacity:
            self.refused += 1
            raise Overloaded(self.name, self.capacity, self.retry_after_s)
        self.in_flight += 1
        try:
            return await self._run_on(await self._sent(fn, args), request, what)
        finally:
            self.in_flight -= 1

    async def _sent(self, fn: Callable[..., Any], args: tuple) -> _Worker:
        """An idle worker that took the task ``fn(*args)``; one that died while idle (it was
        given nothing) is replaced and the next one taken."""
        while True:
            if len(self._workers) + self._starting < self.processes:
                self.start()
            try:
                worker = await asyncio.wait_for(self._queue().get(), START_TIMEOUT_S)
            except asyncio.TimeoutError:
                raise Overloaded(self.name, self.capacity, self.retry_after_s) from None
            try:
                if worker.process.is_alive():
                    worker.conn.send((fn, args))
                    return worker
            except OSError:  # (its pipe closed: it died after the check)
                pass
            self._retire(worker)

    def _retire(self, worker: _Worker) -> None:
        """Stop using ``worker`` (killed if alive) and start its replacement."""
        self._workers.discard(worker)
        worker.kill()
        asyncio.get_running_loop().run_in_executor(None, worker.close)
        if not self._closed:
            self.start()

    async def _run_on(self, worker: _Worker, request: Request | None, what: str) -> Any:
        """The outcome of the task ``worker`` took; it goes back to the idle ones unless it is
        leaving, died, was killed or passed a limit."""
        healthy = False
        try:
            answer = asyncio.ensure_future(self._answer(worker, self.limits.timeout_s))
            gone = asyncio.ensure_future(disconnected(request)) if request is not None else None
            try:
                await asyncio.wait([task for task in (answer, gone) if task is not None],
                                   return_when=asyncio.FIRST_COMPLETED)
            finally:
                if gone is not None and not gone.done():
                    gone.cancel()
            if not answer.done():
                worker.kill()
                await asyncio.wait([answer])
                raise ClientDisconnect()
            kind, value, leaving = answer.result()
            healthy = kind in ("ok", "error") and not leaving
            return self._result(kind, value, what)
        finally:
            if healthy and not self._closed:
                self._queue().put_nowait(worker)
            else:
                self._retire(worker)

    async def _answer(self, worker: _Worker, timeout_s: float) -> tuple[str, Any, bool]:
        """The worker's next message ``(kind, value, leaving)``, ``("died", exitcode, True)``
        when it ended first, or ``("timeout", None, True)`` (the worker killed) after ``timeout_s``."""
        loop = asyncio.get_running_loop()
        ready: asyncio.Future[None] = loop.create_future()

        def wake() -> None:
            if not ready.done():
                ready.set_result(None)

        fds = (worker.conn.fileno(), worker.process.sentinel)
        for fd in fds:
            loop.add_reader(fd, wake)
        try:
            await asyncio.wait_for(ready, timeout_s)
        except asyncio.TimeoutError:
            worker.kill()
            return ("timeout", None, True)
        finally:
            for fd in fds:
                loop.remove_reader(fd)
        if worker.conn.poll():
            try:
                return worker.conn.recv()
            except (EOFError, OSError):
                pass
        await asyncio.to_thread(worker.process.join, 5)
        return ("died", worker.process.exitcode, True)

    def _result(self, kind: str, value: Any, what: str) -> Any:
        if kind == "ok":
            return value
        if kind == "error":
            raise value
        if kind == "memory":
            raise OverParseLimit(f"{what}: reading it needs more memory than a parse may take "
                                 f"({self.limits.memory_bytes // MIB} MiB, TERREX_PARSE_MEMORY_MIB)")
        if kind == "timeout":
            raise OverParseLimit(f"{what}: reading it took longer than a parse may take "
                                 f"({self.limits.timeout_s:g} s, TERREX_PARSE_TIMEOUT_S)")
        if value == -signal.SIGXCPU:
            raise OverParseLimit(f"{what}: reading it took more CPU time than a parse may take "
                                 f"({self.limits.cpu_s:g} s, TERREX_PARSE_CPU_S)")
        cause = f"signal {signal.Signals(-value).name}" if value is not None and value < 0 else f"exit status {value}"
        raise FormatError(f"{what}: the reader crashed on it ({cause}): a malformed file")

    def shutdown(self) -> None:
        """Stop every worker (the service's shutdown)."""
        self._closed = True
        for worker in list(self._workers):
            worker.kill()
            worker.close()
        self._workers.clear()
