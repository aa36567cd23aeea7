"""Where a request's time goes: spans written to a ``Server-Timing`` header (``TERREX_SERVER_TIMING=1``).

The outermost middleware notes when a request reached the app (:data:`BEGAN` in the ASGI scope);
a route that takes part (the plans route) marks each step after it: a span is the time from the
previous mark (``perf_counter_ns``, milliseconds in the header), whichever thread marks it, so
the hand-offs between the event loop and a work thread are spans of their own. What the header
cannot hold (the answer's write to the socket, the framework after the route) is the client's
latency minus the spans' sum. Off by default: nothing is measured then.
"""

from __future__ import annotations

import time
from collections.abc import Mapping
from typing import Any

BEGAN = "terrex.began_ns"  # ASGI scope key: perf_counter_ns() when the request reached the app


class Spans:
    """Consecutive named spans from ``began_ns`` (``perf_counter_ns``) on."""

    def __init__(self, began_ns: int | None = None) -> None:
        self._last = began_ns if began_ns is not None else time.perf_counter_ns()
        self.parts: list[tuple[str, int]] = []

    def mark(self, name: str) -> None:
        """End the span ``name`` now (it began at the previous mark)."""
        now = time.perf_counter_ns()
        self.parts.append((name, now - self._last))
        self._last = now

    def header(self) -> str:
        """The spans as a ``Server-Timing`` value: ``name;dur=ms, ...``."""
        return ", ".join(f"{name};dur={ns / 1e6:.3f}" for name, ns in self.parts)


def spans_for(enabled: bool, scope: Mapping[str, Any]) -> Spans | None:
    """A request's spans when ``enabled`` (from when it reached the app), else None."""
    return Spans(scope.get(BEGAN)) if enabled else None


def mark(spans: Spans | None, name: str) -> None:
    """:meth:`Spans.mark` when there are spans."""
    if spans is not None:
        spans.mark(name)
