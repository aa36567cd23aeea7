"""The process walk of tests/testkit/processes.py (bench/live_server.descendants): a process that
ends while it is walked is passed over, not an error. Round 7's quiet suite failed once on a
worker killed by its test: the walk found its ``/proc/PID/task`` a directory and it was gone when
listed (pathlib's glob checks, then lists). That window cannot be hit on demand; a process gone
before the walk (which bench/live_server's walk then raised on) can."""

import os
import subprocess
import sys

from tests.testkit.processes import descendants, state


def test_an_ended_process_has_no_descendants_and_is_no_error():
    process = subprocess.Popen([sys.executable, "-c", "pass"])
    process.wait()   # reaped: its /proc folder is gone
    assert descendants(process.pid) == []


def test_a_running_child_is_found_below_its_parent():
    process = subprocess.Popen([sys.executable, "-c", "import time; time.sleep(30)"])
    try:
        assert process.pid in descendants(os.getpid())
    finally:
        process.kill()
        process.wait()


def test_a_process_state_is_its_letter_and_cpu_seconds_and_none_once_it_is_gone():
    process = subprocess.Popen([sys.executable, "-c", "import time; time.sleep(30)"])
    try:
        letter, cpu_s = state(process.pid)
        assert letter in "RSD" and 0.0 <= cpu_s < 30.0
    finally:
        process.kill()
        process.wait()
    assert state(process.pid) is None   # reaped: its /proc folder is gone
