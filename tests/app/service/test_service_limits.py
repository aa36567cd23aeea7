"""Bodies over a route's limit are refused with 413 while they stream in (before the client
has finished sending). (Who may read and write: test_service_auth.py.)"""

from __future__ import annotations

import select
import socket
import time

import pytest

from tests.testkit.service import Server

MIB = 1 << 20


@pytest.fixture(scope="module")
def open_server(shared_server):
    """The session's shared service (tests/conftest.py): these requests are refused, nothing is
    stored."""
    return shared_server


def _response_head(sock: socket.socket, timeout_s: float = 10.0) -> str:
    """Status line, headers and (Content-Length) body of the response on ``sock``."""
    sock.settimeout(timeout_s)
    data = b""
    while True:
        head, sep, body = data.partition(b"\r\n\r\n")
        if sep:
            length = next((int(line.split(b":")[1]) for line in head.split(b"\r\n")
                           if line.lower().startswith(b"content-length:")), 0)
            if len(body) >= length:
                return data.decode("latin-1")
        chunk = sock.recv(65536)
        if not chunk:
            return data.decode("latin-1")
        data += chunk


def _stream_chunked(server: Server, path: str, total: int, chunk: int = MIB) -> tuple[int, str]:
    """POST ``total`` bytes in chunks, stopping as soon as the server answers; returns
    (bytes sent when the answer came, response head and start of body)."""
    sock = socket.create_connection(("127.0.0.1", server.port))
    try:
        sock.sendall(f"POST {path} HTTP/1.1\r\nHost: 127.0.0.1\r\nContent-Type: multipart/form-data; boundary=x\r\n"
                     "Transfer-Encoding: chunked\r\n\r\n".encode())
        part = b'--x\r\nContent-Disposition: form-data; name="weights"; filename="w"\r\n\r\n'
        sock.sendall(f"{len(part):x}\r\n".encode() + part + b"\r\n")
        sent, piece = len(part), b"0" * chunk
        while sent < total:
            readable, _, _ = select.select([sock], [], [], 0.0)
            if readable:
                break
            try:
                sock.sendall(f"{len(piece):x}\r\n".encode() + piece + b"\r\n")
            except (BrokenPipeError, ConnectionResetError):
                break
            sent += len(piece)
        deadline = time.monotonic() + 10
        while not select.select([sock], [], [], 0.1)[0] and time.monotonic() < deadline:
            pass
        return sent, _response_head(sock)
    finally:
        sock.close()


def test_chunked_upload_over_the_limit_is_refused_while_streaming(open_server):
    sent, head = _stream_chunked(open_server, "/v1/models/big/versions", total=200 * MIB)
    assert head.startswith("HTTP/1.1 413"), head[:300]
    assert "application/problem+json" in head and "urn:terrex:problem:too-large" in head
    assert 50 * MIB <= sent < 120 * MIB  # refused soon after passing 50 MB, long before 200 MB


def test_declared_length_over_the_limit_is_refused_before_reading(open_server):
    sock = socket.create_connection(("127.0.0.1", open_server.port))
    try:
        sock.sendall(b"POST /v1/jobs HTTP/1.1\r\nHost: x\r\nContent-Type: application/json\r\n"
                     b"Content-Length: 5000000\r\n\r\n")  # and no body at all
        head = _response_head(sock)
    finally:
        sock.close()
    assert head.startswith("HTTP/1.1 413") and "1048576 bytes" in head


def test_limits_are_per_route(open_server):
    with open_server.client() as client:
        # 2 MB is over the 1 MiB limit of the jobs route but well under the maps route's.
        padding = " " * (2 * MIB)
        job = client.post("/v1/jobs", content=b'{"kind": "train"' + padding.encode() + b"}",
                          headers={"content-type": "application/json"})
        assert job.status_code == 413
        big_map = client.post("/v1/maps", content=b'{"resolution": 1, "layers": {"elevation": [[1]]}' + padding.encode() + b"}",
                              headers={"content-type": "application/json"})
        assert big_map.status_code == 201, big_map.text
