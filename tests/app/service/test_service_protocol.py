"""The HTTP protocol of a real ``terrex serve`` (llhttp under app/service/protocol.py's deadlines):
headers over 16 KiB are refused with a 431 problem however they arrive, an unknown method is a
400 problem, pipelined and keep-alive requests are answered in order, and an Upgrade request
is answered as a plain request. (The deadlines themselves: test_service_availability.py.)"""

from __future__ import annotations

import json
import select
import socket

from app.service.protocol import MAX_HEADER_BYTES
from tests.testkit.service import Server


def answers(server: Server, raw: bytes, count: int = 1, timeout_s: float = 10.0) -> list[tuple[bytes, bytes]]:
    """The first ``count`` (head, body) answers to ``raw`` sent on one connection, fewer if it closes."""
    got: list[tuple[bytes, bytes]] = []
    with socket.create_connection(("127.0.0.1", server.port)) as sock:
        sock.sendall(raw)
        sock.settimeout(timeout_s)
        data = b""
        while len(got) < count:
            head, sep, rest = data.partition(b"\r\n\r\n")
            if sep:
                length = next((int(line.split(b":")[1]) for line in head.split(b"\r\n")[1:]
                               if line.lower().startswith(b"content-length:")), 0)
                if len(rest) >= length:
                    got.append((head, rest[:length]))
                    data = rest[length:]
                    continue
            try:
                chunk = sock.recv(65536)
            except ConnectionResetError:
                chunk = b""
            if not chunk:
                break
            data += chunk
    return got


def endless_header(server: Server) -> tuple[bytes, bytes]:
    """The answer to a header value sent 4 KB at a time until the server answers (at most 1 MB)."""
    with socket.create_connection(("127.0.0.1", server.port)) as sock:
        sock.sendall(b"GET /v2/health/live HTTP/1.1\r\nHost: x\r\nX-A: ")
        for _ in range(256):
            if select.select([sock], [], [], 0)[0]:
                break
            try:
                sock.sendall(b"a" * 4096)
            except (BrokenPipeError, ConnectionResetError):
                break
        sock.settimeout(10)
        head, _, body = sock.recv(65536).partition(b"\r\n\r\n")
    return head, body


def test_headers_over_the_limit_get_a_431_however_they_arrive(shared_server):
    line = b"GET /v2/health/live HTTP/1.1\r\nHost: x\r\n"
    over = MAX_HEADER_BYTES + 1024
    variants = {"one long value": line + b"X-A: " + b"a" * over + b"\r\n\r\n",
                "many fields": line + b"".join(b"X-%05d: aaaa\r\n" % i for i in range(over // 12)) + b"\r\n",
                "a long URL": b"GET /v2/health/live?" + b"q" * over + b" HTTP/1.1\r\nHost: x\r\n\r\n"}
    got = {name: answers(shared_server, raw) for name, raw in variants.items()}
    got["a value that never ends"] = [endless_header(shared_server)]
    for name, answered in got.items():
        assert answered, name
        head, body = answered[0]
        assert head.startswith(b"HTTP/1.1 431") and b"application/problem+json" in head, (name, head)
        assert json.loads(body)["type"] == "urn:terrex:problem:too-large", name
    # Just under the limit is an ordinary request.
    fill = MAX_HEADER_BYTES - len(line) - 200
    (head, _), = answers(shared_server, line + b"X-A: " + b"a" * fill + b"\r\n\r\n")
    assert head.startswith(b"HTTP/1.1 200"), head


def test_an_unknown_method_is_a_400_problem(shared_server):
    (head, body), = answers(shared_server, b"BREW /v2/health/live HTTP/1.1\r\nHost: x\r\n\r\n")
    assert head.startswith(b"HTTP/1.1 400") and b"application/problem+json" in head, head
    assert json.loads(body)["status"] == 400


def test_pipelined_and_keep_alive_requests_are_answered_in_order(shared_server):
    ask = b"GET /v2/health/live HTTP/1.1\r\nHost: x\r\n\r\n"
    missing = b"GET /no-such-route HTTP/1.1\r\nHost: x\r\n\r\n"
    got = answers(shared_server, ask + missing + ask, count=3)
    assert [head.split(b" ")[1] for head, _ in got] == [b"200", b"404", b"200"], got


def test_an_upgrade_request_is_answered_as_a_plain_request(shared_server):
    raw = (b"GET /v1/session HTTP/1.1\r\nHost: x\r\nConnection: Upgrade\r\nUpgrade: websocket\r\n"
           b"Sec-WebSocket-Version: 13\r\nSec-WebSocket-Key: dGhlIHNhbXBsZSBub25jZQ==\r\n\r\n")
    (head, body), = answers(shared_server, raw)
    assert head.startswith(b"HTTP/1.1 200"), head
    assert json.loads(body)["token_required"] is False  # the application's answer


def live_count(server: Server) -> float:
    """How many GET /v2/health/live the server's metrics count with status 200."""
    import httpx

    text = httpx.get(server.url("/metrics"), timeout=10).text
    return sum(float(line.rsplit(" ", 1)[1]) for line in text.splitlines()
               if line.startswith('terrex_http_requests_total{method="GET",route="/v2/health/live",status="200"}'))


def test_liveness_is_answered_on_the_wire_and_counted(shared_server):
    before = live_count(shared_server)
    ask = b"GET /v2/health/live HTTP/1.1\r\nHost: x\r\n\r\n"
    with_body = b"GET /v2/health/live HTTP/1.1\r\nHost: x\r\nContent-Length: 5\r\n\r\nhello"
    query = b"GET /v2/health/live?x=1 HTTP/1.1\r\nHost: x\r\n\r\n"  # (another form: the application's)
    got = answers(shared_server, ask + with_body + query + ask, count=4)
    assert [head.split(b" ")[1] for head, _ in got] == [b"200"] * 4, got
    assert all(json.loads(body) == {"status": "live"} for _, body in got)
    assert all(b"content-type: application/json" in head.lower() and b"date:" in head.lower() for head, _ in got)
    assert live_count(shared_server) - before == 4
    # HTTP/1.0 (no keep-alive): answered, then the connection closes.
    (head, body), = answers(shared_server, b"GET /v2/health/live HTTP/1.0\r\n\r\n", count=2)
    assert head.startswith(b"HTTP/1.1 200") and b"connection: close" in head.lower(), head


def test_a_liveness_probe_behind_a_slow_request_keeps_its_place(shared_server):
    """Pipelined behind a request still being answered, the probe is answered after it (in order)."""
    with shared_server.client() as client:
        assert client.get("/v1/maps").status_code == 200
    ask = b"GET /v2/health/live HTTP/1.1\r\nHost: x\r\n\r\n"
    got = answers(shared_server, b"GET /v1/maps HTTP/1.1\r\nHost: x\r\n\r\n" + ask, count=2)
    assert [head.split(b" ")[1] for head, _ in got] == [b"200", b"200"]
    assert "maps" in json.loads(got[0][1]) and json.loads(got[1][1]) == {"status": "live"}
