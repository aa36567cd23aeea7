"""Time limits of tests that time real work: a limit holds on an idle machine and, where other
processes keep the cores busy (a shared CI machine, the suite's load test), scales with the
load per core — the work gets its share of the cores, never less than the idle limit.

The load is the larger of the last minute's load average and the number of processes runnable
right now: the average lags a load that has just started (two busy loops started with a test
take about a minute to show in it), the runnable count follows it at once."""

from __future__ import annotations

import os
from pathlib import Path

LOADAVG = Path("/proc/loadavg")


def runnable_now(loadavg_text: str | None = None) -> int:
    """Processes runnable at this instant (the 4th field of ``/proc/loadavg``, ``running/total``;
    it counts the reading process itself), 0 where the file cannot be read."""
    try:
        text = LOADAVG.read_text() if loadavg_text is None else loadavg_text
        return int(text.split()[3].split("/")[0])
    except (OSError, IndexError, ValueError):
        return 0


def load_per_core(*, load_average: float | None = None, runnable: int | None = None,
                  cores: int | None = None) -> float:
    """The load per core, at least 1: the larger of the last minute's load average and the
    processes runnable now, over the cores. The keywords replace the machine's readings."""
    average = os.getloadavg()[0] if load_average is None else load_average
    now = runnable_now() if runnable is None else runnable
    return max(1.0, max(average, now) / (cores or os.cpu_count() or 1))


def loaded_limit(seconds: float) -> float:
    """``seconds`` (the idle machine's limit) scaled by :func:`load_per_core`."""
    return seconds * load_per_core()
