"""One write per answer (app/service/protocol.py's ``JoinedHead``): a response's head goes to the
socket with its body's first piece, a stream's head at the end of the loop's turn when its body
has not come, and a held head before a close."""

from __future__ import annotations

import asyncio
from types import SimpleNamespace

from app.service.protocol import JoinedHead


class Wire:
    """A transport that records its writes (a ``writelines`` as one)."""

    def __init__(self) -> None:
        self.writes: list[bytes] = []
        self.closed = False

    def write(self, data: bytes) -> None:
        self.writes.append(data)

    def writelines(self, pieces) -> None:  # one system call (a transport's writev)
        self.writes.append(b"".join(pieces))

    def close(self) -> None:
        self.closed = True

    def is_closing(self) -> bool:
        return self.closed


def joined(loop: asyncio.AbstractEventLoop) -> tuple[JoinedHead, SimpleNamespace, Wire]:
    cycle, wire = SimpleNamespace(response_started=False), Wire()
    return JoinedHead(cycle, wire, loop), cycle, wire  # type: ignore[arg-type]  # a stand-in transport


def test_a_head_and_its_body_go_in_one_write():
    async def run() -> list[bytes]:
        transport, cycle, wire = joined(asyncio.get_running_loop())
        cycle.response_started = True  # (uvicorn sets it, then writes the head)
        transport.write(b"HTTP/1.1 200 OK\r\ncontent-length: 2\r\n\r\n")
        transport.write(b"{}")
        await asyncio.sleep(0)  # the loop's turn ends: nothing more is written
        return wire.writes

    assert asyncio.run(run()) == [b"HTTP/1.1 200 OK\r\ncontent-length: 2\r\n\r\n{}"]


def test_a_stream_s_head_goes_out_at_the_end_of_the_loop_s_turn():
    async def run() -> tuple[list[bytes], list[bytes]]:
        transport, cycle, wire = joined(asyncio.get_running_loop())
        cycle.response_started = True
        transport.write(b"HTTP/1.1 200 OK\r\ntransfer-encoding: chunked\r\n\r\n")
        held = list(wire.writes)
        await asyncio.sleep(0)
        transport.write(b"5\r\nhello\r\n")
        return held, wire.writes

    held, writes = asyncio.run(run())
    assert held == []
    assert writes == [b"HTTP/1.1 200 OK\r\ntransfer-encoding: chunked\r\n\r\n", b"5\r\nhello\r\n"]


def test_writes_before_the_response_are_not_held_and_a_close_sends_a_held_head():
    async def run() -> tuple[list[bytes], bool]:
        transport, cycle, wire = joined(asyncio.get_running_loop())
        transport.write(b"HTTP/1.1 100 Continue\r\n\r\n")  # (the cycle's only write before its response)
        cycle.response_started = True
        transport.write(b"HTTP/1.1 500 Internal Server Error\r\n\r\n")
        transport.close()
        await asyncio.sleep(0)
        return wire.writes, wire.closed

    writes, closed = asyncio.run(run())
    assert writes == [b"HTTP/1.1 100 Continue\r\n\r\n", b"HTTP/1.1 500 Internal Server Error\r\n\r\n"]
    assert closed
