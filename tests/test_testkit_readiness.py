"""Waiting for a test server's warm-up on readiness's ``warming`` (tests/testkit/readiness.py),
against answers of a fake service (httpx's MockTransport; no server started): it returns once
``warming`` is null, fails at once where a step failed or the service exited, and says what the
start was doing."""

from __future__ import annotations

import os
from pathlib import Path

import httpx
import pytest

from tests.testkit.readiness import start_state, wait_warm

PENDING = {"seconds": 3.0, "pending": {"compute workers": 2.5}, "failed": [], "late": False}


class FakeProcess:
    """The service's process as a test server holds it: this process (so its children are
    listed), with an exit status once ``exited``."""

    def __init__(self) -> None:
        self.pid = os.getpid()
        self.exited: int | None = None

    def poll(self) -> int | None:
        return self.exited


class FakeServer:
    """A test server whose readiness answers ``warming`` values in turn (the last one again)."""

    def __init__(self, log: Path, *warmings: dict | None) -> None:
        self.process = FakeProcess()
        self.log = log
        log.write_text("terrex serve: warming up\n")
        self.answers = list(warmings)
        self.asked = 0
        self.body = lambda warming: {"ready": True, "warm": warming is None, "warming": warming}

    def client(self) -> httpx.Client:
        def answer(request: httpx.Request) -> httpx.Response:
            assert request.url.path == "/v2/health/ready"
            warming = self.answers[min(self.asked, len(self.answers) - 1)]
            self.asked += 1
            return httpx.Response(200, json=self.body(warming))

        return httpx.Client(base_url="http://service", transport=httpx.MockTransport(answer))


def test_it_returns_once_warming_is_null(tmp_path):
    server = FakeServer(tmp_path / "log", PENDING, PENDING, None)
    wait_warm(server, timeout_s=30)
    assert server.asked == 3


def test_a_failed_step_fails_at_once_with_the_start_state(tmp_path):
    failed = {**PENDING, "pending": {}, "failed": ["compute workers"]}
    server = FakeServer(tmp_path / "log", PENDING, failed)
    with pytest.raises(AssertionError, match="a warm-up step failed") as raised:
        wait_warm(server, timeout_s=300)
    assert "'failed': ['compute workers']" in str(raised.value) and "warming up" in str(raised.value)
    assert server.asked <= 3  # not a wait until the deadline


def test_an_exited_service_fails_at_once(tmp_path):
    server = FakeServer(tmp_path / "log", PENDING)
    server.process.exited = 1
    with pytest.raises(AssertionError, match="exited during its warm-up"):
        wait_warm(server, timeout_s=300)


def test_an_answer_without_warming_fails_at_once(tmp_path):
    server = FakeServer(tmp_path / "log", PENDING)
    server.body = lambda warming: {"type": "urn:terrex:problem:unauthorized", "status": 401}
    with pytest.raises(AssertionError, match="without its warming"):
        wait_warm(server, timeout_s=300)


def test_a_wait_past_its_deadline_says_what_is_pending(tmp_path):
    server = FakeServer(tmp_path / "log", PENDING)
    with pytest.raises(AssertionError, match="timed out") as raised:
        wait_warm(server, timeout_s=0.3)
    assert "'pending': {'compute workers': 2.5}" in str(raised.value)


def test_the_start_state_names_the_processes_readiness_and_the_log(tmp_path):
    state = start_state(FakeServer(tmp_path / "log", PENDING))
    assert state["exit"] is None and isinstance(state["processes"], list)
    assert state["ready"]["warming"] == PENDING and state["log"].endswith("warming up\n")
