"""The start-up warm-up's state, for readiness: what it still waits for, for how long, and
whether that is past its deadline.

The warm-up (app/service/app.py ``warm_up``) compiles the planner, loads the default models and
waits for the worker processes, which come from multiprocessing's forkserver after it imported
torch and the readers, one module after the other in one process: a CPU-starved forkserver
(measured once: 968 s beside two busy loops at a better priority) holds every step that waits
for it. So ``warm`` is true once the warm-up has ended *or* run past :data:`DEADLINE_S`, and
readiness's ``warming`` says, until every step has ended, which steps are pending and for how
long, which failed (the request that needs one reports its error) and whether the warm-up is
``late``: a start that cannot finish is a state readiness shows, not a wait without end.
"""

from __future__ import annotations

import threading
import time
from collections.abc import Callable, Iterator
from contextlib import contextmanager

DEADLINE_S = 300.0  # longer than any warm-up measured on a loaded 2-core machine but the starved one


class Warming:
    """Steps of the warm-up, each pending while its ``with warming.step(name):`` block runs."""

    def __init__(self, deadline_s: float = DEADLINE_S, clock: Callable[[], float] = time.monotonic) -> None:
        self.deadline_s = deadline_s
        self._clock = clock
        self._began = clock()
        self._lock = threading.Lock()
        self._pending: dict[str, float] = {}  # step → when it began
        self._failed: list[str] = []
        self.done = threading.Event()         # set when the warm-up has ended

    @contextmanager
    def step(self, name: str) -> Iterator[None]:
        """A step of the warm-up: pending inside the block, failed if the block raises."""
        with self._lock:
            self._pending[name] = self._clock()
        try:
            yield
        except BaseException:
            with self._lock:
                self._failed.append(name)
            raise
        finally:
            with self._lock:
                self._pending.pop(name, None)

    def state(self) -> dict | None:
        """None once the warm-up has ended with every step done; else ``seconds`` since the
        start, the ``pending`` steps with the seconds each has run, the ``failed`` ones, and
        ``late`` (still running past the deadline)."""
        if self.done.is_set() and not self._failed:
            return None
        now = self._clock()
        with self._lock:
            pending = {name: round(now - began, 1) for name, began in self._pending.items()}
            failed = list(self._failed)
        return {"seconds": round(now - self._began, 1), "pending": pending, "failed": failed,
                "late": not self.done.is_set() and now - self._began > self.deadline_s}

    @property
    def warm(self) -> bool:
        """The warm-up has ended, or run past its deadline (then :meth:`state` says what is pending)."""
        return self.done.is_set() or self._clock() - self._began > self.deadline_s
