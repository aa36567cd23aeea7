"""The liveness probe that :class:`tests.testkit.measured.LiveProbe` runs in a spawned process of
its own: a module of the standard library's imports only, so that each spawned probe starts
without the test kit's (numpy, httpx, the service helpers: 0.4 CPU-s a process at load 11)."""

from __future__ import annotations

import http.client
import time


def probe_every_20_ms(port: int, samples, stop, active) -> None:
    """``GET /v2/health/live`` every 20 ms while ``active`` is set, until ``stop`` is set; puts
    ``(monotonic time at the answer, latency ms)`` on ``samples`` (a failed probe: infinite).
    Idle, it waits for ``active`` without a connection (the service closes one that sends no
    request within its header timeout; each active spell opens its own)."""
    connection = None
    while not stop.is_set():
        if not active.is_set():
            if connection is not None:
                connection.close()
                connection = None
            active.wait()
            continue
        if connection is None:
            connection = http.client.HTTPConnection("127.0.0.1", port, timeout=10)
        began = time.perf_counter()
        try:
            connection.request("GET", "/v2/health/live")
            response = connection.getresponse()
            response.read()
            ok = response.status == 200
        except (OSError, http.client.HTTPException):
            ok = False
            connection.close()
            connection = http.client.HTTPConnection("127.0.0.1", port, timeout=10)
        samples.put((time.monotonic(), (time.perf_counter() - began) * 1000 if ok else float("inf")))
        stop.wait(0.02)
    if connection is not None:
        connection.close()
