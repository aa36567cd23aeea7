"""A real server measured while it answers one request (no tests here): the seconds to the
answer, the peak RSS growth of the server process and of each of its worker processes, and the
latency of ``GET /v2/health/live`` polled every 20 ms during it over a keep-alive connection
from a process of its own (:func:`watching`), beside the same probe of a bare asyncio server
that does nothing else (``bench.mixed_load.control_server``): the floor the machine's scheduler
sets for any probe at that moment.

The targets of issue 26 (2 s, live p99 50 ms) are figures of an idle machine; the suite runs on
loaded 2-core machines, where a parse gets a fraction of a core and any probe waits for the
scheduler. So :func:`assert_in_time` scales the seconds by the load average per core
(``tests.testkit.timing.loaded_limit``) and allows the liveness target on top of 3 × the control probe's p99 in the same window:
bounds that still catch what issue 26 found (answers after 54–180 s, liveness stalled 5–25 s),
while the figures themselves are printed and reported (docs/performance.md).

The peak is the kernel's ``VmHWM``, reset to the current RSS before the request by writing 5 to
``/proc/PID/clear_refs`` (where that is not allowed, the growth is measured up to the
all-time peak: an upper bound).
"""

from __future__ import annotations

import http.client
import multiprocessing
import os
import time
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from dataclasses import dataclass, field
from pathlib import Path

import httpx
import numpy as np

from bench.mixed_load import control_server
from tests.testkit.live_probe import probe_every_20_ms
from tests.testkit.processes import descendants
from tests.testkit.readiness import wait_warm
from tests.testkit.service import Server, free_port
from tests.testkit.timing import loaded_limit

# every hostile request of issue 26: answered within this, the server's memory kept within this
MAX_SECONDS = 2.0
MAX_REFUSED_GROWTH_MB = 300.0
MAX_LIVE_P99_MS = 50.0


def _status_kib(pid: int, name: str) -> int:
    for line in Path(f"/proc/{pid}/status").read_text().splitlines():
        if line.startswith(name + ":"):
            return int(line.split()[1])
    raise RuntimeError(f"no {name} for process {pid}")


def _reset_peak(pid: int) -> int | None:
    """The RSS (KiB) of ``pid`` after resetting its peak to it (None: it has ended)."""
    try:
        Path(f"/proc/{pid}/clear_refs").write_text("5")
    except OSError:
        pass
    try:
        return _status_kib(pid, "VmRSS")
    except (OSError, RuntimeError):  # ended, or a zombie
        return None


class LiveProbe:
    """:func:`~tests.testkit.live_probe.probe_every_20_ms` in a process of its own (a probe
    thread of the test process would wait for the test's GIL while it encodes a large upload,
    and measure that), on the server and on a control server of its own, probing only inside
    :meth:`probing` (:func:`measure`'s request): probing every 20 ms for a module's whole life
    cost 0.73-0.95 CPU-s per 20 s beside an idle server (docs/testing.md, rounds 11 and 12)."""

    def __init__(self, port: int) -> None:
        context = multiprocessing.get_context("spawn")
        self._ready = context.Event()
        self._active = context.Event()  # the probes probe while it is set
        control_port = free_port()
        self._control = context.Process(target=control_server, args=(control_port, self._ready), daemon=True)
        self._probes = []
        for probed in (port, control_port):
            samples, stop = context.Queue(), context.Event()
            process = context.Process(target=probe_every_20_ms, args=(probed, samples, stop, self._active), daemon=True)
            self._probes.append((samples, stop, process, []))

    def start(self) -> "LiveProbe":
        self._control.start()
        if not self._ready.wait(loaded_limit(60)):
            raise AssertionError(f"the control server did not start within {loaded_limit(60):g} s")
        for _, _, process, _ in self._probes:
            process.start()
        with self.probing():  # each answers: it is running
            pass
        return self

    @contextmanager
    def probing(self) -> Iterator[None]:
        """The probes probing for the block, from an answer of each after its start on (so a
        stall at the block's start is seen)."""
        since = time.monotonic()
        self._active.set()
        try:
            for samples, _, _, kept in self._probes:
                while not kept or kept[-1][0] <= since:
                    kept.append(samples.get(timeout=loaded_limit(60)))
            yield
        finally:
            self._active.clear()

    def between(self, first: float, last: float) -> tuple[list[float], list[float]]:
        """Latencies (ms) of the probes of the server and of the control server answered from
        ``first`` to ``last`` (monotonic seconds), waiting for the one after ``last`` (call it
        inside :meth:`probing`)."""
        windows = []
        for k, (samples, _, _, kept) in enumerate(self._probes):
            while not kept or kept[-1][0] <= last:
                kept.append(samples.get(timeout=loaded_limit(30)))
            windows.append([ms for at, ms in kept if first <= at])
            self._probes[k] = (*self._probes[k][:3], kept[-1:])
        return windows[0], windows[1]

    def stop(self) -> None:
        for _, stop, _, _ in self._probes:
            stop.set()
        self._active.set()  # (an idle probe waits for it)
        for _, _, process, _ in self._probes:
            process.join(15)
            if process.is_alive():
                process.kill()
        self._control.kill()
        self._control.join(15)


@contextmanager
def watching(server) -> Iterator[LiveProbe]:
    """A :class:`LiveProbe` on ``server`` for :func:`measure`, for the duration of the block."""
    probe = LiveProbe(server.port).start()
    server.live_probe = probe
    try:
        yield probe
    finally:
        probe.stop()
        del server.live_probe


def settle(server, quiet_ms: float = 20.0, probes: int = 10, timeout_s: float = 120.0) -> None:
    """Wait until the server's start-up work is done: its warm-up ended with every step done
    (readiness's ``warming`` null, :func:`tests.testkit.readiness.wait_warm`: the planner
    compiled, the compute workers' models loaded, so their memory no longer grows during a
    measured request; a failed step fails at once, showing the start's state), then ``probes``
    liveness answers in a row faster than ``quiet_ms`` within ``timeout_s`` scaled by the load
    per core (a hang guard)."""
    wait_warm(server)
    timeout_s = loaded_limit(timeout_s)
    deadline = time.monotonic() + timeout_s
    connection = http.client.HTTPConnection("127.0.0.1", server.port, timeout=10)
    quiet = 0
    try:
        while quiet < probes:
            if time.monotonic() > deadline:
                raise AssertionError(f"liveness did not settle under {quiet_ms} ms within {timeout_s} s")
            began = time.perf_counter()
            connection.request("GET", "/v2/health/live")
            connection.getresponse().read()
            quiet = quiet + 1 if (time.perf_counter() - began) * 1000 < quiet_ms else 0
            time.sleep(0.05)
    finally:
        connection.close()


@contextmanager
def serving(data_dir: Path, **options) -> Iterator:
    """A started :data:`Server` (``options`` as it takes them) with the product's compute worker
    processes and its work priorities (the measured bounds are the product's), settled
    (:func:`settle`) and watched (:func:`watching`) for the block, then stopped."""
    server = Server(data_dir, **{"compute_workers": True, "product_priorities": True, **options}).start()
    try:
        settle(server)
        with watching(server):
            yield server
    finally:
        server.stop()


@dataclass
class Measured:
    """One request's answer and what it cost the server."""

    response: httpx.Response
    seconds: float
    server_mb: float                 # peak RSS growth of the server process
    workers_mb: dict[int, float] = field(default_factory=dict)  # per worker process alive before and after
    live_ms: list[float] = field(default_factory=list)
    control_ms: list[float] = field(default_factory=list)  # the control server's probe meanwhile

    @property
    def worker_mb(self) -> float:
        return max(self.workers_mb.values(), default=0.0)

    @property
    def live_p99_ms(self) -> float:
        return float(np.percentile(self.live_ms, 99)) if self.live_ms else float("nan")

    @property
    def control_p99_ms(self) -> float:
        return float(np.percentile(self.control_ms, 99)) if self.control_ms else float("nan")

    def line(self) -> str:
        return (f"{self.response.status_code} in {self.seconds * 1000:.0f} ms, server +{self.server_mb:.1f} MB, "
                f"workers +{self.worker_mb:.1f} MB, live p99 {self.live_p99_ms:.1f} ms "
                f"({len(self.live_ms)} probes; control p99 {self.control_p99_ms:.1f} ms, "
                f"load {os.getloadavg()[0]:.1f})")


def measure(server, send: Callable[[httpx.Client], httpx.Response], timeout_s: float = 60.0) -> Measured:
    """``send(client)`` against ``server`` (``bench/live_server.Server``, under :func:`watching`),
    measured."""
    pid = server.process.pid
    before = {p: rss for p in [pid, *descendants(pid)] if (rss := _reset_peak(p)) is not None}
    with httpx.Client(base_url=server.base, timeout=timeout_s) as client, server.live_probe.probing():
        began = time.monotonic()
        response = send(client)
        ended = time.monotonic()
        live_ms, control_ms = server.live_probe.between(began, ended)
    growth = {}
    for p, rss in before.items():
        try:
            growth[p] = (_status_kib(p, "VmHWM") - rss) / 1024
        except (OSError, RuntimeError):  # a worker replaced meanwhile
            continue
    server_mb = growth.pop(pid)
    measured = Measured(response, ended - began, server_mb, growth, live_ms, control_ms)
    print(f"\n{measured.line()}: {response.text[:160]}")
    return measured


def assert_refused(measured: Measured, status: int | tuple[int, ...], *words: str,
                   max_seconds: float = MAX_SECONDS) -> dict:
    """A problem+json answer of ``status`` whose detail holds ``words``, within the targets of
    issue 26 (seconds, memory of the server and its workers, liveness during it)."""
    response = measured.response
    statuses = (status,) if isinstance(status, int) else status
    assert response.status_code in statuses, (response.status_code, response.text[:500])
    assert response.headers["content-type"].startswith("application/problem+json"), response.headers
    problem = response.json()
    assert problem["status"] == response.status_code and all(w in problem["detail"] for w in words), problem
    if response.status_code in (503, 507):
        assert int(response.headers["retry-after"]) >= 1
    assert measured.server_mb < MAX_REFUSED_GROWTH_MB and measured.worker_mb < MAX_REFUSED_GROWTH_MB, measured.line()
    assert_in_time(measured, max_seconds)
    return problem


def assert_in_time(measured: Measured, max_seconds: float = MAX_SECONDS) -> None:
    """Answered within ``max_seconds`` × the load per core, with a liveness p99 within the target
    plus 3 × the control probe's (module docstring: bounds for a loaded machine)."""
    assert measured.seconds < loaded_limit(max_seconds), measured.line()
    assert measured.live_p99_ms < MAX_LIVE_P99_MS + 3 * measured.control_p99_ms, measured.line()


def store_orphans(data_dir: Path) -> list[str]:
    """Files of a store's data folder that no row of its database refers to, and files left in
    ``tmp/`` or under a temporary name (the store's promise: none, whatever happened)."""
    import sqlite3

    with sqlite3.connect(f"file:{data_dir / 'terrex.db'}?mode=ro", uri=True) as db:
        known = {table: {row[0] for row in db.execute(f"SELECT {column} FROM {table}")}
                 for table, column in (("maps", "id"), ("datasets", "id"), ("costmaps", "id"), ("models", "digest"))}
    found = [str(path.relative_to(data_dir)) for path in (data_dir / "tmp").rglob("*")]
    for folder in ("maps", "datasets", "costmaps"):
        found += [str(path.relative_to(data_dir)) for path in (data_dir / folder).rglob("*")
                  if path.is_file() and (path.name.startswith(".") or path.name.split(".")[0] not in known[folder])]
    found += [str(path.relative_to(data_dir)) for path in (data_dir / "models").glob("*")
              if path.name not in known["models"]]
    return sorted(found)
