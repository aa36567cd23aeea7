"""The service's work threads and worker processes run ``TERREX_WORKER_NICE`` nice levels below
its own process (default 5: the event loop keeps the CPU first); a malformed value stops the start."""

import os
import threading

import pytest

from app.service.settings import Settings
from app.service.work import DEFAULT_WORKER_NICE, NICE_VARIABLE, lower_thread_priority, worker_nice
from costmodel.core.errors import TerrexError


def nice_of_a_lowered_thread() -> int:
    """The nice value of a fresh thread after ``lower_thread_priority`` (as a work thread starts)."""
    seen = []

    def lowered() -> None:
        lower_thread_priority()
        seen.append(os.getpriority(os.PRIO_PROCESS, threading.get_native_id()))

    thread = threading.Thread(target=lowered)
    thread.start()
    thread.join()
    return seen[0]


@pytest.mark.skipif(not os.path.exists("/proc/self/task"), reason="a nice value per thread is Linux's")
def test_a_work_thread_is_lowered_by_the_setting(monkeypatch):
    own = os.getpriority(os.PRIO_PROCESS, 0)
    monkeypatch.delenv(NICE_VARIABLE, raising=False)
    assert worker_nice() == DEFAULT_WORKER_NICE == 5
    assert nice_of_a_lowered_thread() == min(19, own + 5)
    monkeypatch.setenv(NICE_VARIABLE, "0")
    assert worker_nice() == 0 and nice_of_a_lowered_thread() == own
    monkeypatch.setenv(NICE_VARIABLE, " 2 ")
    assert worker_nice() == 2 and nice_of_a_lowered_thread() == min(19, own + 2)
    assert os.getpriority(os.PRIO_PROCESS, 0) == own                   # the calling thread is not changed


@pytest.mark.parametrize("raw", ["-1", "five", "2.5"])
def test_a_malformed_value_stops_the_start_with_a_clear_error(monkeypatch, raw):
    monkeypatch.setenv(NICE_VARIABLE, raw)
    with pytest.raises(TerrexError, match=f"TERREX_WORKER_NICE must be a whole number, 0 or more, got '{raw}'"):
        Settings.from_env()
