"""Waiting on conditions with deadlines (never on fixed sleeps): what every test that waits uses."""

from __future__ import annotations

import time
from collections.abc import Callable
from typing import TypeVar

T = TypeVar("T")


def wait_until(predicate: Callable[[], T], timeout_s: float = 120.0, what: str = "condition",
               interval_s: float = 0.05, describe: Callable[[], object] | None = None,
               max_interval_s: float | None = None) -> T:
    """Poll ``predicate()`` every ``interval_s`` until it is truthy and return its value; an
    AssertionError naming ``what`` (and the last value, and ``describe()``'s account of the state
    where given) once ``timeout_s`` seconds have passed. With ``max_interval_s`` the interval
    grows by half after each try up to it: a condition that holds soon is seen soon, and a long
    wait does not take the cores it waits for with its polls (a poll that costs ~9 ms of CPU
    every 0.05 s is a sixth of a core)."""
    deadline = time.monotonic() + timeout_s
    while True:
        value = predicate()
        if value:
            return value
        if time.monotonic() > deadline:
            state = f"; {describe()}" if describe is not None else ""
            raise AssertionError(f"timed out after {timeout_s:g} s waiting for {what} (last: {value!r}{state})")
        time.sleep(interval_s)
        if max_interval_s is not None:
            interval_s = min(max_interval_s, interval_s * 1.5)
