"""Deadlines on the wire: uvicorn's httptools protocol (llhttp, a C parser) with a header
deadline, a header size limit and a body rate floor.

uvicorn closes idle keep-alive connections (``timeout_keep_alive``) but waits forever for a
request's headers or body, so a few hundred slow clients (slow-loris: headers a byte at a
time; a body trickled at 1 byte/s) hold connections open for as long as they like. This
protocol adds three rules, all in the event loop and cheap:

- **headers**: a request's headers must be complete ``header_timeout_s`` after the connection
  opened or the previous response ended (a total deadline: headers are small), and hold at
  most :data:`MAX_HEADER_BYTES` (request line included; llhttp itself has no limit and its
  binding buffers a header value until it ends);
- **body**: while a body is arriving, every window of ``body_timeout_s`` must bring at least
  ``body_min_bytes`` (or the body's end). A slow but moving upload (a 500 MB file at any
  rate a real link has) goes on for as long as it takes; a trickle does not. Time in which
  the service itself stopped reading (flow control: the application is behind) does not
  count against the client.

A request that misses a deadline gets ``408 Request Timeout`` (when a response can still be
sent) and the connection is closed; the application sees a client disconnect, and the
request counts under status 408 in the metrics (``scope["terrex.timed_out"]``). Headers over
the limit get ``431``. A request that is not HTTP at all (llhttp refuses it: a malformed
request line, an unknown method, a bad ``Content-Length``) gets ``400``; both as RFC 9457
problem details like every error.

**Liveness on the wire.** ``GET`` of :attr:`DeadlineProtocol.live_path` (``/v2/health/live``),
when no earlier request of the connection is still being answered, is answered here, in the
parser's callback, with the liveness route's own body: it still comes from the event loop
(which is what it attests), but it does not queue as a task behind the other requests'
callbacks of the loop's turn nor pass the framework's middleware and routing (~0.25 ms of the
loop's CPU each). It is counted in the metrics like any request (``on_live``). Any other
form of the route (a query string, ``HEAD``, a pipelined request behind an unanswered one)
goes to the application.

**One write per answer.** uvicorn writes a response's head (status line and headers) as soon
as the application sends ``http.response.start`` and its body at ``http.response.body``: two
socket writes, two segments, and a client that may wake for the head alone. Each request's
cycle writes through a :class:`JoinedHead`, which holds the head until the body's first
piece (or the end of the event loop's turn, for a stream whose body comes later) and writes
both at once.

The wire's state comes from the parser's callbacks (``on_message_begin`` →
``on_headers_complete`` → ``on_message_complete``) and the response's end: between the last
two the body is arriving, between a message's end and its response's end the request is the
application's and no deadline runs.
"""

from __future__ import annotations

import asyncio
import json
import time
from collections.abc import Callable

from uvicorn.protocols.http.httptools_impl import HttpToolsProtocol

TIMED_OUT = "terrex.timed_out"
MAX_HEADER_BYTES = 16 * 1024  # h11's default (uvicorn's other protocol): request line and header fields
RESPONSE = (b"HTTP/1.1 %d %s\r\ncontent-type: application/problem+json\r\nconnection: close\r\n"
            b"content-length: %d\r\n\r\n%s")


def problem_bytes(status: int, reason: str, slug: str | None, detail: str) -> bytes:
    """A whole problem+json response, written to the wire before (or instead of) the application."""
    body = json.dumps({"type": f"urn:terrex:problem:{slug}" if slug else "about:blank", "title": reason,
                       "status": status, "detail": detail}).encode()
    return RESPONSE % (status, reason.encode(), len(body), body)


class JoinedHead:
    """A request cycle's transport (uvicorn's ``RequestResponseCycle.transport``) that holds the
    response's head, the cycle's first write once its response has started, until the next
    write, which takes it along, or the end of the loop's turn (module docstring)."""

    def __init__(self, cycle, transport: asyncio.Transport, loop: asyncio.AbstractEventLoop) -> None:
        self._cycle = cycle
        self._transport = transport
        self._loop = loop
        self._held: bytes | None = None
        self._head_seen = False

    def write(self, data: bytes) -> None:
        if self._held is not None:  # one system call, without copying a large body (uvloop: writev)
            held, self._held = self._held, None
            self._transport.writelines((held, data))
            return
        if not self._head_seen and self._cycle.response_started:
            self._head_seen = True
            self._held = data
            self._loop.call_soon(self.flush)
            return
        self._transport.write(data)

    def flush(self) -> None:
        """Write a head still held (a streamed answer's body had not come in the loop's turn)."""
        if self._held is not None:
            held, self._held = self._held, None
            if not self._transport.is_closing():
                self._transport.write(held)

    def close(self) -> None:
        self.flush()
        self._transport.close()

    def is_closing(self) -> bool:
        return self._transport.is_closing()


class HeadersTooLarge(Exception):
    """Raised in a parser callback: llhttp stops, uvicorn answers through :meth:`send_400_response`."""


class DeadlineProtocol(HttpToolsProtocol):
    """HttpToolsProtocol with the header deadline and size limit and the body rate floor (class
    attributes, set by :func:`protocol_with_deadlines`)."""

    header_timeout_s = 10.0
    body_timeout_s = 10.0
    body_min_bytes = 8192

    _timer: asyncio.TimerHandle | None = None
    _phase: str | None = None   # "headers", "body" or None (no deadline: request in the app)
    _window_bytes = 0           # bytes received since the phase (or the body window) began
    _header_bytes = 0           # request line and header fields of the message being parsed
    _partial_header_bytes = 0   # bytes of the reads that were all headers of the message being parsed
    _messages = 0               # messages begun on this connection
    _message_open = False       # between on_message_begin and on_message_complete
    _headers_done = False       # the open message's headers are complete
    _too_large = False
    _inline = False             # the open message is answered here (liveness), not by the application
    live_path: bytes | None = None
    live_body = b""
    on_live: Callable[[float], None] | None = None  # metrics: (seconds from the headers to the answer)

    def connection_made(self, transport: asyncio.Transport) -> None:  # type: ignore[override]  # uvicorn's base takes a BaseTransport
        super().connection_made(transport)
        self._start("headers")

    def connection_lost(self, exc: Exception | None) -> None:
        self._stop()
        super().connection_lost(exc)

    def data_received(self, data: bytes) -> None:
        self._window_bytes += len(data)  # (before the parse: an answer written in it opens a new window)
        in_headers, message = self._message_open and not self._headers_done, self._messages
        super().data_received(data)
        self._follow()
        # A header value arriving in pieces reaches on_header only at its end, so the pieces that
        # were all headers of one message are counted too (the piece it began in is not: a
        # header may pass the limit by one read, at most 256 KiB, before it is refused).
        if in_headers and message == self._messages and self._message_open and not self._headers_done:
            self._partial_header_bytes += len(data)
            if self._partial_header_bytes > MAX_HEADER_BYTES and not self.transport.is_closing():
                self._refuse_headers()

    def on_message_begin(self) -> None:
        super().on_message_begin()
        self._message_open, self._headers_done, self._header_bytes = True, False, 0
        self._messages += 1
        self._partial_header_bytes = 0

    def on_url(self, url: bytes) -> None:
        self._count_header_bytes(len(url))
        super().on_url(url)

    def on_header(self, name: bytes, value: bytes) -> None:
        self._count_header_bytes(len(name) + len(value) + 4)
        super().on_header(name, value)

    def on_headers_complete(self) -> None:
        self._headers_done = True
        if self.url == self.live_path and self.parser.get_method() == b"GET" and not self.pipeline \
                and (self.cycle is None or self.cycle.response_complete):
            self._answer_live()
            return
        earlier = self.cycle
        super().on_headers_complete()
        cycle = self.cycle
        if cycle is not None and cycle is not earlier:  # (a request it refused started none)
            cycle.transport = JoinedHead(cycle, self.transport, self.loop)  # type: ignore[assignment]  # the cycle only writes, closes and asks is_closing

    def on_body(self, body: bytes) -> None:
        if not self._inline:  # (a body sent with the liveness GET is read and dropped)
            super().on_body(body)

    def on_message_complete(self) -> None:
        self._message_open = False
        if self._inline:
            self._inline = False
            if not self.transport.is_closing():
                self._stop()  # the next request's header deadline runs from this answer's end
                self.on_response_complete()
            return
        super().on_message_complete()

    def _answer_live(self) -> None:
        """The liveness answer, written now (module docstring)."""
        began = time.perf_counter()
        self._inline = True
        keep_alive = self.parser.should_keep_alive() and time.monotonic() < self.deadline
        head = [b"HTTP/1.1 200 OK\r\n"]
        head.extend(b"%s: %s\r\n" % pair for pair in self.server_state.default_headers)
        head.append(b"content-type: application/json\r\ncontent-length: %d\r\n" % len(self.live_body))
        if not keep_alive:
            head.append(b"connection: close\r\n")
        self.transport.write(b"".join(head) + b"\r\n" + self.live_body)
        if not keep_alive:
            self.transport.close()
        if self.on_live is not None:
            self.on_live(time.perf_counter() - began)

    def on_response_complete(self) -> None:
        super().on_response_complete()
        self._follow()

    def send_400_response(self, msg: str) -> None:
        if self._too_large:
            self._refuse_headers()
            return
        self.transport.write(problem_bytes(400, "Bad Request", None, msg))
        self.transport.close()

    def _count_header_bytes(self, count: int) -> None:
        self._header_bytes += count
        if self._header_bytes > MAX_HEADER_BYTES:
            self._too_large = True
            raise HeadersTooLarge

    def _refuse_headers(self) -> None:
        self._stop()
        self.transport.write(problem_bytes(431, "Request Header Fields Too Large", "too-large",
                                           f"the request line and headers exceed {MAX_HEADER_BYTES} bytes"))
        self.transport.close()

    def _wire_phase(self) -> str | None:
        """What the connection waits for from the client now: "headers", "body" or nothing."""
        if self._message_open:
            return "body" if self._headers_done else "headers"
        cycle = self.cycle
        return "headers" if cycle is None or cycle.response_complete else None

    def _follow(self) -> None:
        """Start, keep or stop the deadline for the state the request is in now."""
        if self.transport.is_closing():
            self._stop()
            return
        phase = self._wire_phase()
        if phase is None:
            self._stop()
        elif phase != self._phase:
            self._start(phase)

    def _start(self, phase: str) -> None:
        self._stop()
        self._phase = phase
        self._window_bytes = 0
        delay = self.header_timeout_s if phase == "headers" else self.body_timeout_s
        self._timer = self.loop.call_later(delay, self._expired)

    def _stop(self) -> None:
        if self._timer is not None:
            self._timer.cancel()
            self._timer = None
        self._phase = None

    def _expired(self) -> None:
        self._timer = None
        if self.transport.is_closing():
            return
        if self._phase == "body":
            if self._window_bytes >= self.body_min_bytes or self.flow.read_paused:
                self._start("body")  # moving, or waiting for the service: a new window
                return
            self._close(f"the request body arrived slower than {self.body_min_bytes} bytes per "
                        f"{self.body_timeout_s:g} s")
        elif self._phase == "headers":
            started = self._message_open or self._window_bytes > 0
            self._close(f"the request headers did not arrive within {self.header_timeout_s:g} s" if started else None)

    def _close(self, detail: str | None) -> None:
        """Answer 408 if nothing was answered yet and a request was begun, then close."""
        cycle = self.cycle
        in_app = cycle is not None and not cycle.response_complete
        if detail is not None and not (in_app and cycle.response_started):
            self.transport.write(problem_bytes(408, "Request Timeout", "timeout", detail))
        if in_app:
            cycle.scope[TIMED_OUT] = True  # type: ignore[literal-required]  # the scope carries this key of ours beside ASGI's
            cycle.disconnected = True       # the application's answer, if any, goes nowhere
            cycle.message_event.set()       # its pending receive() sees the disconnect
        self._stop()
        self.transport.close()


def protocol_with_deadlines(header_timeout_s: float, body_timeout_s: float, body_min_bytes: int,
                            live: tuple[str, bytes, Callable[[float], None]] | None = None) -> type:
    """A :class:`DeadlineProtocol` subclass with these limits, for ``uvicorn.run(http=...)``;
    ``live``: (path, body, metrics callback) of the liveness route answered on the wire."""
    attributes: dict = {"header_timeout_s": header_timeout_s, "body_timeout_s": body_timeout_s,
                        "body_min_bytes": body_min_bytes}
    if live is not None:
        attributes.update(live_path=live[0].encode(), live_body=live[1], on_live=staticmethod(live[2]))
    return type("TerrexHttpProtocol", (DeadlineProtocol,), attributes)
