"""A real ``terrex serve`` in a child process on a free loopback port over a data folder, and
raw-socket clients for it: what the service benchmark and the service tests drive over HTTP."""

from __future__ import annotations

import http.client
import json
import os
import signal
import socket
import subprocess
import sys
import time
from collections.abc import Callable
from pathlib import Path
from typing import TYPE_CHECKING

import httpx

if TYPE_CHECKING:
    import numpy as np

REPO = Path(__file__).resolve().parents[1]
START_TIMEOUT_S = 240.0  # a deadline (it returns once up): a loaded 2-core machine can need minutes


def free_port() -> int:
    with socket.socket() as sock:
        sock.bind(("127.0.0.1", 0))
        return sock.getsockname()[1]


class Server:
    """``terrex serve --no-seed`` (unless ``seed``) as a child process; ``env`` adds variables;
    ``repo`` and ``python``: another checkout's service (a baseline run side by side)."""

    def __init__(self, data_dir: Path, *, seed: bool = False, env: dict[str, str] | None = None,
                 preexec_fn: Callable[[], None] | None = None, repo: Path = REPO, python: str = sys.executable) -> None:
        self.data_dir = Path(data_dir)
        self.repo = Path(repo)
        self.python = python
        self.seed = seed
        self.env = env or {}
        self.preexec_fn = preexec_fn  # run in the child before it starts (e.g. a resource limit)
        self.port = 0
        self.process: subprocess.Popen | None = None
        self.log = self.data_dir.parent / f"{self.data_dir.name}-server.log"

    @property
    def base(self) -> str:
        return f"http://127.0.0.1:{self.port}"

    def url(self, path: str) -> str:
        return self.base + path

    def start(self) -> "Server":
        self.port = free_port()
        command = [self.python, "-m", "app.cli.main", "serve", "--port", str(self.port),
                   "--data-dir", str(self.data_dir), "--log-level", "warning"]
        if not self.seed:
            command.append("--no-seed")
        env = {**os.environ, "TERREX_JOB_THREADS": "1", **self.env}
        with open(self.log, "ab") as log:
            self.process = subprocess.Popen(command, cwd=self.repo, env=env, stdout=log, stderr=subprocess.STDOUT,
                                            preexec_fn=self.preexec_fn)
        deadline = time.monotonic() + START_TIMEOUT_S
        while time.monotonic() < deadline:
            if self.process.poll() is not None:
                raise RuntimeError(f"terrex serve exited with {self.process.returncode}: {self.log.read_text()[-2000:]}")
            if answers_live(self.port):
                return self
            time.sleep(0.05)
        self.kill()
        raise RuntimeError(f"terrex serve did not come up in {START_TIMEOUT_S} s: {self.log.read_text()[-2000:]}")

    def client(self, token: str | None = None) -> httpx.Client:
        headers = {"Authorization": f"Bearer {token}"} if token else {}
        # plain HTTP on loopback: no TLS context to build (certifi's ~47 ms of CPU per client)
        return httpx.Client(base_url=self.base, timeout=60, headers=headers, verify=False)

    def kill(self) -> None:
        """SIGKILL: no shutdown code runs (a crash, a power cut of the process)."""
        if self.process is not None and self.process.poll() is None:
            self.process.send_signal(signal.SIGKILL)
            self.process.wait(10)

    def stop(self) -> None:
        """SIGTERM: uvicorn's orderly shutdown."""
        if self.process is not None and self.process.poll() is None:
            self.process.terminate()
            try:
                self.process.wait(30)
            except subprocess.TimeoutExpired:
                self.kill()


def answers_live(port: int) -> bool:
    """Whether a server on loopback ``port`` answers GET /v2/health/live with 200. Over
    ``http.client``: a try costs ~0.1 ms of CPU where ``httpx.get`` costs ~40 ms (it builds a
    client and its TLS context each time), which the readiness poll of a start spent every 0.1 s
    while the server it waited for needed the cores."""
    connection = http.client.HTTPConnection("127.0.0.1", port, timeout=1)
    try:
        connection.request("GET", "/v2/health/live")
        return connection.getresponse().status == 200
    except (OSError, http.client.HTTPException):  # refused while it starts, a reset, a timeout
        return False
    finally:
        connection.close()


def process_cpu_seconds(pid: int) -> float:
    """User + system CPU seconds of process ``pid`` so far (``/proc/PID/stat``; its children not counted)."""
    fields = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()
    return (int(fields[11]) + int(fields[12])) / os.sysconf("SC_CLK_TCK")


def thread_cpu_ns(pid: int) -> dict[int, int]:
    """Each thread of process ``pid``: its CPU time so far, ns (``/proc/PID/task/TID/schedstat``'s
    time on a CPU: nanoseconds, where ``/proc/PID/stat`` counts 10-ms ticks); a thread that ends
    during the walk is passed over."""
    times = {}
    for task in Path(f"/proc/{pid}/task").iterdir():
        try:
            times[int(task.name)] = int((task / "schedstat").read_text().split()[0])
        except OSError:
            continue
    return times


def descendants(pid: int) -> list[int]:
    """Every process below ``pid`` (Linux: ``/proc/PID/task/*/children``); a process or thread
    that ends during the walk is passed over (its ``/proc`` folder goes with it)."""
    found: list[int] = []
    pending = [pid]
    while pending:
        above = pending.pop()
        try:
            tasks = list(Path(f"/proc/{above}/task").iterdir())
        except OSError:
            continue
        for task in tasks:
            try:
                children = [int(c) for c in (task / "children").read_text().split()]
            except OSError:
                continue
            found.extend(children)
            pending.extend(children)
    return found


def server_cpu_ns(server: Server) -> dict[str, int]:
    """The server's CPU so far, ns: its event loop's thread (the process's main thread), its
    other threads, and its worker processes (the forkserver's children included)."""
    assert server.process is not None
    pid = server.process.pid
    threads = thread_cpu_ns(pid)
    loop = threads.pop(pid, 0)
    return {"loop": loop, "threads": sum(threads.values()),
            "processes": sum(sum(thread_cpu_ns(child).values()) for child in descendants(pid)
                             if Path(f"/proc/{child}").exists())}


def cpu_per_plan(before: dict[str, int], after: dict[str, int], plans: int) -> dict[str, float]:
    """µs of CPU per plan between two :func:`server_cpu_ns` readings."""
    parts = {f"{part}_cpu_us": (after[part] - before[part]) / plans / 1000 for part in before}
    return {**parts, "server_cpu_us": sum(parts.values())}


def costmap_values(body: bytes) -> "np.ndarray":
    """A costmap answer's ``.npy`` body (``format=npy``: ``[H, W]`` or ``[K, H, W]``), read with
    its header checked against the cell budget before anything of its size is made (what a
    server answers is outside input to the bench)."""
    import math

    from costmodel.core.budget import check_map_cells
    from costmodel.io.npyfile import read_npy_bytes

    return read_npy_bytes(body, lambda shape: check_map_cells(shape[-2], shape[-1], "costmap", math.prod(shape[:-2])))


def upload_model(client: httpx.Client, name: str, model_dir: Path) -> httpx.Response:
    files = {"weights": ("model.safetensors", (model_dir / "model.safetensors").read_bytes(), "application/octet-stream"),
             "card": ("card.json", (model_dir / "card.json").read_bytes(), "application/json")}
    return client.post(f"/v1/models/{name}/versions", files=files)


def probe_liveness(port: int, seconds: float, out, started=None) -> None:
    """Time GET /v2/health/live every 20 ms for ``seconds`` over one keep-alive connection,
    as a liveness probe does (a process of its own: the test's threads do not slow it);
    ``started`` (an event, optional) is set once the first probe has been answered."""
    connection, latencies = http.client.HTTPConnection("127.0.0.1", port, timeout=30), []
    deadline = time.monotonic() + seconds
    while time.monotonic() < deadline:
        began = time.perf_counter()
        connection.request("GET", "/v2/health/live")
        response = connection.getresponse()
        response.read()
        latencies.append((time.perf_counter() - began) * 1000 if response.status == 200 else float("inf"))
        if started is not None:
            started.set()
        time.sleep(0.02)
    out.put(latencies)


def post_json(connection: http.client.HTTPConnection, path: str, body: dict) -> tuple[int, bytes]:
    """(status, body) of a JSON POST over a keep-alive ``http.client`` connection: the lean
    client of the benches' overhead figures (httpx spends ~0.7 ms of CPU on each request)."""
    connection.request("POST", path, json.dumps(body).encode(), {"Content-Type": "application/json"})
    response = connection.getresponse()
    return response.status, response.read()


def raw_post(server: Server, path: str, body: dict) -> socket.socket:
    """A connected socket with a whole POST sent (cheap for the test: no client library)."""
    data = json.dumps(body).encode()
    sock = socket.create_connection(("127.0.0.1", server.port))
    sock.sendall(f"POST {path} HTTP/1.1\r\nHost: x\r\nContent-Type: application/json\r\n"
                 f"Content-Length: {len(data)}\r\n\r\n".encode() + data)
    return sock


def read_answer(sock: socket.socket, timeout_s: float) -> tuple[int, dict[str, str], bytes, float]:
    """(status, headers, body, seconds until the answer was complete) of a raw request."""
    began, data = time.monotonic(), b""
    sock.settimeout(timeout_s)
    while True:
        head, sep, body = data.partition(b"\r\n\r\n")
        if sep:
            lines = head.decode("latin-1").split("\r\n")
            headers = {k.lower(): v.strip() for k, _, v in (line.partition(":") for line in lines[1:])}
            if len(body) >= int(headers.get("content-length", 0)):
                return int(lines[0].split()[1]), headers, body, time.monotonic() - began
        chunk = sock.recv(65536)
        if not chunk:
            raise AssertionError(f"connection closed before a whole answer: {data[:200]!r}")
        data += chunk
