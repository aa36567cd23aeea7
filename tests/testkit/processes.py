"""The processes a test watches, read from Linux's ``/proc``: whether one is still running, its
parent and name, the processes below it. A process that ends meanwhile reads as gone."""

from __future__ import annotations

import os
from pathlib import Path

from bench.live_server import descendants   # the walk the benches use too; the tests import it from here

CLOCK_TICKS = os.sysconf("SC_CLK_TCK")


def _stat_fields(pid: int) -> list[str] | None:
    """``/proc/PID/stat`` after the command name (state first), None when the process is gone."""
    try:
        return Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()
    except (OSError, IndexError):
        return None


def alive(pid: int) -> bool:
    """Whether process ``pid`` is running: not gone and not a zombie (an ended process whose exit
    status is all that is left)."""
    fields = _stat_fields(pid)
    return fields is not None and fields[0] not in ("Z", "X")


def parent(pid: int) -> int | None:
    """The parent of process ``pid`` (None: gone)."""
    fields = _stat_fields(pid)
    return None if fields is None else int(fields[1])


def state(pid: int) -> tuple[str, float] | None:
    """Process ``pid``'s state letter (``R`` running, ``S`` sleeping, ``Z`` zombie...) and the
    CPU-seconds (user + system) it has used itself so far; None when it is gone."""
    fields = _stat_fields(pid)
    return None if fields is None else (fields[0], (int(fields[11]) + int(fields[12])) / CLOCK_TICKS)


def name(pid: int) -> str | None:
    """Process ``pid``'s name as ``ps`` shows it (``/proc/PID/comm``; None: gone)."""
    try:
        return Path(f"/proc/{pid}/comm").read_text().strip()
    except OSError:
        return None


def tree_cpu_seconds(pid: int) -> float:
    """CPU-seconds (user + system) used so far by ``pid`` and the processes under it, the ended
    ones they waited for included (``/proc/PID/stat``: utime, stime, cutime, cstime). An ended
    process whose parent did not wait for it (an orphan reaped by init) is not counted."""
    total = 0
    for each in (pid, *descendants(pid)):
        fields = _stat_fields(each)
        if fields is not None:
            total += sum(int(value) for value in fields[11:15])
    return total / CLOCK_TICKS
