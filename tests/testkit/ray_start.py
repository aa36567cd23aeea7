"""A local Ray instance for the tests, started again where a start timed out, with what the
failed start left ended first.

Ray 2.61 waits a fixed 30 s for its raylet to register with its GCS (``raylet_start_wait_time_s``
in ``ray/_private/node.py``, no setting) and then raises "The current node timed out during
startup"; on a loaded machine (round 10's decisive run: about 20 of them) the raylet takes
longer. The failed start's ``Node`` is never made Ray's global one, so ``ray.shutdown()`` does
not end the GCS, raylet and helpers it started: they are the processes below this one that the
try started, and they are killed before the next try (or before the error is raised). Retrying
alone is not enough under a heavy load (at a 1-minute load of ~40 on 2 cores three tries in a
row timed out, round 11), so Ray's wait is also made as long as the suite's other hang guards:
30 s scaled by the load per core (:func:`patient_raylet_wait`)."""

from __future__ import annotations

import os
import signal
import time
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from typing import TypeVar

from tests.testkit.processes import alive, descendants
from tests.testkit.timing import loaded_limit
from tests.testkit.waiting import wait_until

T = TypeVar("T")

STARTUP_TIMEOUT = "timed out during startup"   # Ray's message when its raylet did not register in time
START_TRIES = 3
RAYLET_WAIT_S = 30.0   # Ray's own, on an idle machine


def end_processes_started_since(before: set[int], timeout_s: float = 30.0) -> list[int]:
    """SIGKILL every process below this one that is not in ``before`` (the pids below it when the
    failed try began) and wait until they are gone; their pids."""
    started = [pid for pid in descendants(os.getpid()) if pid not in before]
    for pid in started:
        try:
            os.kill(pid, signal.SIGKILL)
        except OSError:
            pass                                   # ended meanwhile
    wait_until(lambda: not any(alive(pid) for pid in started), timeout_s, "a failed start's processes to end",
               describe=lambda: [pid for pid in started if alive(pid)])
    return started


def start_retrying(start: Callable[[], T], *, tries: int, retry_if: Callable[[Exception], bool]) -> T:
    """``start()``, tried up to ``tries`` times while it raises an error that ``retry_if`` accepts;
    after every failed try the processes it started below this one are ended (so that neither
    the next try nor the suite's leftover check finds them)."""
    for attempt in range(1, tries + 1):
        before = set(descendants(os.getpid()))
        try:
            return start()
        except Exception as error:
            end_processes_started_since(before)
            if not retry_if(error) or attempt == tries:
                raise
    raise ValueError(f"tries must be at least 1, not {tries}")


@contextmanager
def patient_raylet_wait(seconds: float) -> Iterator[None]:
    """Meanwhile, each of Ray's look-ups of a starting node (``ray._private.services.get_node``,
    which its start calls in a loop that gives up 30 s after the first miss) itself polls until
    the node has registered or ``seconds`` have passed. Where Ray has no such function, nothing
    changes (the retries remain)."""
    from ray._private import services

    original = getattr(services, "get_node", None)
    if original is None:
        yield
        return

    def get_node(*args, **kwargs):
        deadline = time.monotonic() + seconds
        while True:
            try:
                return original(*args, **kwargs)
            except RuntimeError:                   # not registered yet (Ray's own loop catches the same)
                if time.monotonic() > deadline:
                    raise
                time.sleep(0.5)

    services.get_node = get_node
    try:
        yield
    finally:
        services.get_node = original


def start_local_ray(*, tries: int = START_TRIES, **options) -> str:
    """``ray.init(address="local", **options)`` with Ray's wait for its raylet scaled by the load
    per core, and again (up to ``tries`` in all) where it still timed out during start-up; the
    instance's GCS address."""
    import ray

    def timed_out(error: Exception) -> bool:
        ray.shutdown()                             # whatever global state the failed try set
        return STARTUP_TIMEOUT in str(error)

    def start() -> None:
        with patient_raylet_wait(loaded_limit(RAYLET_WAIT_S)):
            ray.init(address="local", **options)

    start_retrying(start, tries=tries, retry_if=timed_out)
    return ray.get_runtime_context().gcs_address
