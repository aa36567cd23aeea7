"""Time limits of tests that time real work: a limit holds on an idle machine and, where other
processes keep the cores busy (a shared CI machine, the suite's load test), scales with the
load per core over the last minute — the work gets its share of the cores, never less than
the idle limit."""

from __future__ import annotations

import os


def load_per_core() -> float:
    """The last minute's load average per core, at least 1."""
    return max(1.0, os.getloadavg()[0] / (os.cpu_count() or 1))


def loaded_limit(seconds: float) -> float:
    """``seconds`` (the idle machine's limit) scaled by :func:`load_per_core`."""
    return seconds * load_per_core()
