"""How many pytest-xdist workers ``make check`` starts: 2 where two cores are idle now, else 0.

The cores' idle share is sampled over :data:`SAMPLE_S` from ``/proc/stat`` rather than read from
the 1-minute load average, which trails the machine by a minute: right after a busy run the
average is still 2-4 while the cores are idle, and the check ran in one process (about 50 s
against 30 s with two workers, idle). On a busy machine two workers share one session's CPU and
the second collection of the tier is only more work, so there it stays one process. Stdlib only:
the Makefile runs it with the system's python3 before anything is installed.
"""

from __future__ import annotations

import os
import time

SAMPLE_S = 0.3
IDLE_CORES = 1.5  # idle cores (of the sample) that make the second worker worth its collection


def cpu_times() -> tuple[int, int]:
    """(idle + iowait, total) jiffies of all cores since boot (``/proc/stat``'s ``cpu`` line)."""
    with open("/proc/stat") as stat:
        values = [int(field) for field in stat.readline().split()[1:]]
    return values[3] + values[4], sum(values)


def idle_cores(sample_s: float = SAMPLE_S) -> float:
    """Cores idle on average over the next ``sample_s`` seconds."""
    idle0, total0 = cpu_times()
    time.sleep(sample_s)
    idle1, total1 = cpu_times()
    return (idle1 - idle0) / max(total1 - total0, 1) * (os.cpu_count() or 1)


def check_workers() -> int:
    """2 where at least :data:`IDLE_CORES` cores are idle now, else 0 (one process)."""
    return 2 if idle_cores() >= IDLE_CORES else 0


if __name__ == "__main__":
    try:
        print(check_workers())
    except (OSError, ValueError, IndexError):  # no /proc/stat (not Linux): one process
        print(0)
