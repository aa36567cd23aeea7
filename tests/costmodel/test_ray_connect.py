"""Joining a Ray cluster in bounded time (issue 18, docs/scale-out.md): an address whose port
accepts connections but never answers is a clear error at the connect deadline. The check runs
in this process (one gRPC request with a deadline; no Ray instance is started here)."""

from __future__ import annotations

import socket
import time

import pytest

pytest.importorskip("ray", reason="Ray is not installed (pip install -e '.[ray]'): its tests skip")

from costmodel.core.errors import TerrexError
from costmodel.learn.ray_support import connect
from tests.testkit.timing import loaded_limit


@pytest.mark.slow  # two 0.5 s deadlines run out, and gRPC's import
def test_a_port_that_accepts_but_never_answers_is_an_error_at_the_deadline():
    # the kernel completes each TCP handshake (the listen backlog); nobody reads or answers
    with socket.create_server(("127.0.0.1", 0)) as mute:
        address = f"127.0.0.1:{mute.getsockname()[1]}"
        for given in (address, f"ray://{address}"):
            started = time.monotonic()
            with pytest.raises(TerrexError, match=f"could not connect to the Ray cluster at {given} within 0.5 s"):
                connect(given, timeout_s=0.5)
            assert time.monotonic() - started < loaded_limit(5), given
