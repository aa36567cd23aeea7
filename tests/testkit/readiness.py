"""Waiting for a test server's start to finish on the state the service gives for it: readiness's
``warming`` (``GET /v2/health/ready``: null once every warm-up step has ended, none failed; else
the pending steps with their seconds and the failed ones), never on a guess of how long a start
takes. A start that fails says so at once, and a wait that outlasts its hang guard shows what the
start was doing: the processes below the service, readiness and the end of its log."""

from __future__ import annotations

import httpx

from app.service.warming import DEADLINE_S
from tests.testkit.processes import descendants, name
from tests.testkit.service import Server, polled
from tests.testkit.timing import loaded_limit
from tests.testkit.waiting import wait_until

LOG_TAIL_CHARS = 3000


def readiness(client: httpx.Client) -> dict:
    """The service's readiness body (a 503's too: not ready yet), or ``{"error": ...}`` where it
    does not answer."""
    try:
        return polled(client, "/v2/health/ready").json()
    except (httpx.HTTPError, ValueError) as error:
        return {"error": repr(error)}


def start_state(server: Server) -> dict:
    """What a start that does not come up shows: the processes below the service (pid, name),
    its exit status if it ended, its readiness and the end of its log."""
    pid = server.process.pid
    with server.client() as client:
        ready = readiness(client)
    return {"exit": server.process.poll(), "processes": [(child, name(child)) for child in descendants(pid)],
            "ready": ready, "log": server.log.read_text()[-LOG_TAIL_CHARS:]}


def wait_warm(server: Server, timeout_s: float = DEADLINE_S) -> None:
    """Wait until the service's warm-up has ended with every step done (readiness's ``warming``
    null). An AssertionError with :func:`start_state` at once where a step failed or the service
    exited, and once ``timeout_s`` (the product's own warm-up deadline, a hang guard on an idle
    machine) scaled by the load per core has passed."""

    def ended() -> bool:
        if server.process.poll() is not None:
            raise AssertionError(f"the service exited during its warm-up: {start_state(server)}")
        ready = readiness(client)
        if "error" in ready:  # not answering (yet): the hang guard's to judge
            return False
        if "warming" not in ready:  # another answer (a token asked for): never what is waited for
            raise AssertionError(f"readiness answered without its warming: {ready}")
        warming = ready["warming"]
        if warming is not None and warming["failed"]:
            raise AssertionError(f"a warm-up step failed: {start_state(server)}")
        return warming is None

    with server.client() as client:  # one client (a TLS context each), one keep-alive connection
        wait_until(ended, loaded_limit(timeout_s), "the service's warm-up (readiness's warming null)",
                   interval_s=0.1, max_interval_s=1.0, describe=lambda: start_state(server))
