"""tests/testkit/ray_start.py: a start that failed is tried again only for the error it is told
to retry, and what each failed try started below this process is ended first (the Ray module's
start: a timed-out ``ray.init`` leaves its GCS and raylet running)."""

import subprocess
import sys

import pytest

from tests.testkit.processes import alive
from tests.testkit.ray_start import STARTUP_TIMEOUT, patient_raylet_wait, start_retrying


def sleeper() -> subprocess.Popen:
    return subprocess.Popen([sys.executable, "-c", "import time; time.sleep(60)"])


def test_a_failed_try_is_retried_after_its_processes_are_ended():
    started: list[subprocess.Popen] = []

    def start() -> subprocess.Popen:
        started.append(sleeper())                       # what a try leaves running (Ray: its GCS, raylet)
        if len(started) < 3:
            raise RuntimeError(f"The current node {STARTUP_TIMEOUT}.")
        return started[-1]

    try:
        kept = start_retrying(start, tries=3, retry_if=timed_out)
        assert kept is started[2] and alive(kept.pid)                # the successful try's process stays
        assert [alive(process.pid) for process in started[:2]] == [False, False]
    finally:
        for process in started:
            process.kill()
            process.wait()


def timed_out(error: Exception) -> bool:
    return STARTUP_TIMEOUT in str(error)


@pytest.mark.parametrize(("messages", "tries"), [([f"node {STARTUP_TIMEOUT}", "bad option"], 5),   # not retried
                                                 ([f"node {STARTUP_TIMEOUT}"] * 2, 2)])           # out of tries
def test_another_error_or_the_last_try_s_is_raised_after_its_processes_are_ended(messages, tries):
    started: list[subprocess.Popen] = []

    def start() -> None:
        started.append(sleeper())
        raise RuntimeError(messages[len(started) - 1])

    try:
        with pytest.raises(RuntimeError, match=messages[-1]):
            start_retrying(start, tries=tries, retry_if=timed_out)
        assert len(started) == len(messages) and not any(alive(process.pid) for process in started)
    finally:
        for process in started:
            process.kill()
            process.wait()


def test_ray_s_node_look_up_waits_for_the_node_within_the_deadline(monkeypatch):
    services = pytest.importorskip("ray._private.services", reason="Ray is not installed")
    misses = []

    def get_node(gcs_address: str, node_id: str) -> dict:
        if len(misses) < 3:                     # a raylet that registers on the fourth look-up
            misses.append(node_id)
            raise RuntimeError("node not found")
        return {"NodeID": node_id}

    monkeypatch.setattr(services, "get_node", get_node)
    with patient_raylet_wait(30.0):
        assert services.get_node("gcs", "n1") == {"NodeID": "n1"} and len(misses) == 3
    assert services.get_node is get_node                                      # Ray's own again after
    misses.clear()
    with patient_raylet_wait(0.0), pytest.raises(RuntimeError, match="node not found"):
        services.get_node("gcs", "n2")                                        # past the deadline: Ray's error
