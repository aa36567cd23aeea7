"""app/service/protocol.py in process, on a recording transport (no server: microseconds): the
liveness GET is answered by the protocol without the application, any other request reaches
the application, and headers over the limit are refused before they end. (The protocol
against real clients: tests/app/service/test_service_protocol.py, test_service_availability.py.)"""

from __future__ import annotations

import asyncio

import pytest
from uvicorn.config import Config
from uvicorn.server import ServerState

from app.service.protocol import MAX_HEADER_BYTES, protocol_with_deadlines


class RecordingTransport(asyncio.Transport):
    """What the protocol writes, and whether it closed the connection."""

    def __init__(self) -> None:
        super().__init__()
        self.written, self.closed = b"", False

    def write(self, data) -> None:
        self.written += bytes(data)

    def close(self) -> None:
        self.closed = True

    def is_closing(self) -> bool:
        return self.closed

    def get_extra_info(self, name, default=None):
        return {"peername": ("127.0.0.1", 5000), "sockname": ("127.0.0.1", 8000)}.get(name, default)

    def pause_reading(self) -> None:
        pass

    def resume_reading(self) -> None:
        pass


async def until(condition) -> None:
    """Let the loop run the application's task until ``condition()`` holds."""
    while not condition():
        await asyncio.sleep(0)


@pytest.fixture
def wire():
    """(protocol, transport, the application's calls, the liveness answers counted) on a fresh loop."""
    loop = asyncio.new_event_loop()
    calls: list[str] = []
    counted: list[float] = []

    async def app(scope, receive, send) -> None:
        calls.append(scope["path"])
        await send({"type": "http.response.start", "status": 204, "headers": []})
        await send({"type": "http.response.body", "body": b""})

    protocol_class = protocol_with_deadlines(10.0, 10.0, 8192, live=("/v2/health/live", b'{"status":"live"}',
                                                                     counted.append))
    protocol = protocol_class(Config(app, lifespan="off", log_level="warning"), ServerState(), {}, _loop=loop)
    transport = RecordingTransport()
    protocol.connection_made(transport)
    yield protocol, transport, calls, counted, loop
    protocol.connection_lost(None)
    loop.close()


def test_liveness_is_answered_by_the_protocol_alone(wire):
    protocol, transport, calls, counted, loop = wire
    protocol.data_received(b"GET /v2/health/live HTTP/1.1\r\nHost: x\r\n\r\n")
    head, _, body = transport.written.partition(b"\r\n\r\n")
    assert head.startswith(b"HTTP/1.1 200 OK") and body == b'{"status":"live"}' and b"content-length: 17" in head
    assert calls == [] and len(counted) == 1 and not transport.closed  # no task, kept alive
    deadline = protocol._timer
    protocol.data_received(b"GET /v2/health/live HTTP/1.1\r\nHost: x\r\n\r\n")
    assert protocol._timer is not deadline  # each answer starts the next request's header deadline anew
    protocol.data_received(b"GET /v2/health/live?full=1 HTTP/1.1\r\nHost: x\r\n\r\n")  # another form: the app's
    loop.run_until_complete(asyncio.wait_for(until(lambda: transport.written.count(b"HTTP/1.1 ") == 3), 10))
    assert calls == ["/v2/health/live"] and transport.written.count(b"HTTP/1.1 ") == 3


def test_headers_over_the_limit_are_refused_before_they_end(wire):
    protocol, transport, calls, _, _ = wire
    protocol.data_received(b"GET / HTTP/1.1\r\nHost: x\r\nX-A: ")
    for _ in range(MAX_HEADER_BYTES // 1000 + 1):
        protocol.data_received(b"a" * 1000)
    assert transport.written.startswith(b"HTTP/1.1 431") and transport.closed and calls == []


def test_a_large_body_before_a_pipelined_request_is_not_taken_for_its_headers(wire):
    protocol, transport, calls, _, loop = wire
    body = b"b" * (4 * MAX_HEADER_BYTES)
    protocol.data_received(b"POST /upload HTTP/1.1\r\nHost: x\r\nContent-Length: %d\r\n\r\n" % len(body) + body
                           + b"GET /v2/health/live HTTP/1.1\r\nHost: x\r\n")  # (the next request's headers begun)
    protocol.data_received(b"X-A: a\r\n")
    assert b" 431 " not in transport.written and not transport.closed
    protocol.data_received(b"\r\n")
    loop.run_until_complete(asyncio.wait_for(until(lambda: transport.written.count(b"HTTP/1.1 ") == 2), 10))
    assert calls == ["/upload", "/v2/health/live"] and b" 431 " not in transport.written
