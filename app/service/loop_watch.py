"""What delays the event loop: a sampler for diagnosis (``TERREX_LOOP_WATCH_FILE``, off by default).

A task on the event loop notes the time every :data:`BEAT_S`; a thread of its own looks every
:data:`BEAT_S` whether the note is older than :data:`STALL_S`. While it is, the loop is late
(running a long callback, or waiting for the GIL or the CPU), and each look samples the stacks
of every thread (``sys._current_frames``): the loop thread's innermost frames say what the loop
is doing, the other threads' say who else was running Python. At shutdown the counts go to the
file as JSON: stalls, their lengths, the frames seen most by thread kind, the loop thread's CPU
time and its time runnable but waiting for a CPU (``/proc/self/task/TID/schedstat``), numba's
compile events and, on asyncio's loop, each kind of callback's count, wall and CPU time.

The sampler itself takes the GIL once per look (microseconds): it is for measuring, not for
production. Threads waiting on a lock, a queue or a selector are not counted as busy.
"""

from __future__ import annotations

import asyncio
import json
import sys
import threading
import time
import traceback
from collections import Counter
from pathlib import Path

BEAT_S = 0.001   # the loop's note and the thread's look, seconds
STALL_S = 0.005  # a note older than this: the loop is late
FRAMES = 4       # innermost frames kept per sample
TOP = 25         # stacks written per thread kind
IDLE = ("threading.py", "queue.py", "selectors.py", "concurrent/futures/thread.py", "loop_watch.py")


def _stack(frame, depth: int = FRAMES) -> str:
    summary = traceback.extract_stack(frame)[-depth:]
    return " < ".join(f"{Path(f.filename).name}:{f.lineno} {f.name}" for f in reversed(summary))


def _schedstat(tid: int) -> tuple[int, int]:
    """(ns on a CPU, ns runnable but waiting for one) of a thread so far (Linux; zeros elsewhere)."""
    try:
        run, wait, _ = Path(f"/proc/self/task/{tid}/schedstat").read_text().split()
        return int(run), int(wait)
    except (OSError, ValueError):
        return 0, 0


def _state(tid: int) -> str:
    """A thread's scheduler state: R running or runnable (waiting for a CPU), S sleeping (on a
    lock, the GIL among them, or in a system call), ... ('?' where unknown)."""
    try:
        return Path(f"/proc/self/task/{tid}/stat").read_text().rpartition(")")[2].split()[0]
    except (OSError, IndexError):
        return "?"


def _idle(frame) -> bool:
    return frame.f_code.co_filename.endswith(IDLE)


def _compiles():
    """A numba listener of compile events: ``seen`` maps function → [count, seconds]. (numba
    is imported only when the loop is watched.)"""
    from numba.core import event

    class Compiles(event.Listener):
        def __init__(self) -> None:
            self.seen: dict[str, list[float]] = {}
            self._began: dict[int, float] = {}

        def on_start(self, event) -> None:
            self._began[threading.get_ident()] = time.perf_counter()

        def on_end(self, event) -> None:
            dispatcher = event.data.get("dispatcher") if isinstance(event.data, dict) else None
            name = getattr(getattr(dispatcher, "py_func", None), "__qualname__", "?")
            entry = self.seen.setdefault(name, [0, 0.0])
            entry[0] += 1
            entry[1] += time.perf_counter() - self._began.pop(threading.get_ident(), time.perf_counter())

    listener = Compiles()
    event.register("numba:compile", listener)
    return listener


def _callback_name(handle: asyncio.Handle) -> str:
    callback = handle._callback  # type: ignore[attr-defined]  # asyncio's private field: the callback a handle runs
    owner = getattr(callback, "__self__", None)
    if isinstance(owner, asyncio.Task):
        coro = owner.get_coro()
        return f"task {getattr(coro, '__qualname__', '?')}"
    return getattr(callback, "__qualname__", type(callback).__name__)


class _Callbacks:
    """The event loop's callbacks timed (``asyncio.Handle._run`` wrapped while watching):
    name → [count, wall seconds, CPU seconds, longest wall seconds]."""

    def __init__(self) -> None:
        self.seen: dict[str, list[float]] = {}
        self._original = asyncio.events.Handle._run

    def install(self) -> None:
        original, seen = self._original, self.seen

        def timed(handle: asyncio.Handle) -> None:
            wall, cpu = time.perf_counter(), time.thread_time()
            try:
                original(handle)
            finally:
                wall, cpu = time.perf_counter() - wall, time.thread_time() - cpu
                entry = seen.setdefault(_callback_name(handle), [0, 0.0, 0.0, 0.0])
                entry[0] += 1
                entry[1] += wall
                entry[2] += cpu
                entry[3] = max(entry[3], wall)

        asyncio.events.Handle._run = timed  # type: ignore[method-assign,assignment]  # timed while watching, put back at the stop

    def remove(self) -> None:
        asyncio.events.Handle._run = self._original  # type: ignore[method-assign]  # asyncio's own, back

    def top(self) -> list:
        rows = sorted(self.seen.items(), key=lambda item: -item[1][1])[:TOP]
        return [[name, int(n), round(1000 * wall, 1), round(1000 * cpu, 1), round(1000 * longest, 1)]
                for name, (n, wall, cpu, longest) in rows]


class LoopWatch:
    """Samples the threads while the event loop is late; :meth:`stop` writes the counts to ``path``."""

    def __init__(self, path: Path) -> None:
        self.path = path
        self.beat = time.perf_counter()
        self.loop_thread = threading.get_ident()
        self.loop_tid = threading.get_native_id()
        self.sched_began = (0, 0)
        self.loop_states: Counter[str] = Counter()
        self.stalls: list[float] = []
        self.loop_frames: Counter[str] = Counter()
        self.busy_frames: Counter[str] = Counter()
        self.samples = 0
        self.watch_late = 0.0
        self.watch_tid = 0
        self.watch_sched_began = self.watch_sched_ended = (0, 0)
        self.compiles_seen: dict[str, list[float]] = {}
        self.callbacks = _Callbacks()
        self.timed = False
        self.loop_kind = ""
        self._stop = threading.Event()
        self._task: asyncio.Task | None = None
        self._thread = threading.Thread(target=self._watch, name="terrex-loop-watch", daemon=True)

    async def _note(self) -> None:
        while True:
            self.beat = time.perf_counter()
            await asyncio.sleep(BEAT_S)

    def start(self) -> None:
        """Start noting (call on the event loop) and watching."""
        self.loop_thread = threading.get_ident()
        self.loop_tid = threading.get_native_id()
        self.sched_began = _schedstat(self.loop_tid)
        self.started = time.perf_counter()
        loop = asyncio.get_running_loop()
        self._task = loop.create_task(self._note())
        self._thread.start()
        self.compiles_seen = _compiles().seen
        self.loop_kind = f"{type(loop).__module__}.{type(loop).__name__}"
        self.timed = isinstance(loop, asyncio.BaseEventLoop)  # (uvloop's callbacks are not Python objects)
        if self.timed:
            self.callbacks.install()

    def _watch(self) -> None:
        stall_began = None
        self.watch_tid = threading.get_native_id()
        self.watch_sched_began = _schedstat(self.watch_tid)
        while True:
            asleep = time.perf_counter()
            if self._stop.wait(BEAT_S):
                self.watch_sched_ended = _schedstat(self.watch_tid)  # (gone with the thread)
                break
            # this thread's own lateness: waiting for a CPU (schedstat tells) or for the GIL (the rest)
            self.watch_late += max(0.0, time.perf_counter() - asleep - BEAT_S)
            late = time.perf_counter() - self.beat
            if late <= STALL_S:
                if stall_began is not None:
                    self.stalls.append(time.perf_counter() - stall_began)
                    stall_began = None
                continue
            stall_began = stall_began or self.beat
            self.samples += 1
            self.loop_states[_state(self.loop_tid)] += 1
            me = threading.get_ident()
            for ident, frame in sys._current_frames().items():
                if ident == self.loop_thread:
                    self.loop_frames[_stack(frame)] += 1
                elif ident != me and not _idle(frame):
                    self.busy_frames[_stack(frame)] += 1

    def stop(self) -> None:
        """Stop, and write the counts (JSON) to the file."""
        self._stop.set()
        if self._task is not None:
            self._task.cancel()
        self._thread.join(1.0)
        if self.timed:
            self.callbacks.remove()
        stalls = sorted(self.stalls)
        run, wait = (now - then for now, then in zip(_schedstat(self.loop_tid), self.sched_began))
        watch_wait = self.watch_sched_ended[1] - self.watch_sched_began[1]
        report = {"stall_s": STALL_S, "stalls": len(stalls), "samples": self.samples,
                  "stall_ms_p50": round(1000 * stalls[len(stalls) // 2], 2) if stalls else None,
                  "stall_ms_max": round(1000 * stalls[-1], 2) if stalls else None,
                  "stalled_ms_total": round(1000 * sum(stalls), 1),
                  "watched_s": round(time.perf_counter() - self.started, 1),
                  "loop_thread_cpu_s": round(run / 1e9, 2), "loop_thread_runqueue_wait_s": round(wait / 1e9, 2),
                  "watch_thread_late_s": round(self.watch_late, 2),
                  "watch_thread_runqueue_wait_s": round(watch_wait / 1e9, 2),
                  "loop_thread_states_when_late": dict(self.loop_states),
                  "loop_thread": self.loop_frames.most_common(TOP),
                  "other_threads_busy": self.busy_frames.most_common(TOP),
                  "event_loop": self.loop_kind,
                  "loop_callbacks_n_wall_cpu_longest_ms": self.callbacks.top() if self.timed else None,
                  "numba_compiles": {name: [n, round(seconds, 3)] for name, (n, seconds) in self.compiles_seen.items()}}
        self.path.write_text(json.dumps(report, indent=1))
