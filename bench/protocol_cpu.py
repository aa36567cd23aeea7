"""The service process's CPU per request, two or more services side by side in one run.

    python bench/protocol_cpu.py --variant main:/work/main --variant branch:. --rounds 4

A variant is ``NAME:REPO[:KEY=VALUE,...]`` as in bench/service_ab.py: ``terrex serve --no-seed``
of that checkout. Round after round (the order reversed every other round), each variant gets
``--requests`` ``GET /v2/health/live`` over one keep-alive ``http.client`` connection, then the
same number of ``GET /no-such-route`` (FastAPI's 404 problem); the figure is the server
process's CPU time (``/proc/PID/stat``: user + system, its worker processes not counted) over
those requests divided by their number, in µs: the HTTP protocol's parse and write plus the
application's own work, which is the same code in every variant that shares the application.

Prints ONE JSON line: per variant and route, the figure of each round and their median.
"""

from __future__ import annotations

import argparse
import http.client
import json
import statistics
import sys
import tempfile
import time
from pathlib import Path

import httpx

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from live_server import Server, process_cpu_seconds  # noqa: E402 - after the sys.path line above
from service_ab import parse_variant  # noqa: E402 - after the sys.path line above

ROUTES = {"live": "/v2/health/live", "not_found": "/no-such-route"}


def wait_warm(server: Server, timeout_s: float = 600.0) -> None:
    """Until readiness says ``warm`` (the service's worker pools are up)."""
    deadline = time.monotonic() + timeout_s
    while not httpx.get(server.url("/v2/health/ready"), timeout=30).json()["warm"]:
        if time.monotonic() > deadline:
            raise RuntimeError(f"{server.base} not warm in {timeout_s} s")
        time.sleep(0.5)


def cpu_per_request_us(server: Server, path: str, requests: int) -> float:
    """The server process's CPU (µs) per ``GET path`` over one keep-alive connection."""
    assert server.process is not None
    connection = http.client.HTTPConnection("127.0.0.1", server.port, timeout=60)
    try:
        connection.request("GET", path)  # the connection is open and the route warm before the clock
        connection.getresponse().read()
        before = process_cpu_seconds(server.process.pid)
        for _ in range(requests):
            connection.request("GET", path)
            connection.getresponse().read()
        return (process_cpu_seconds(server.process.pid) - before) / requests * 1e6
    finally:
        connection.close()


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--variant", action="append", required=True, help="NAME:REPO[:KEY=VALUE,...]")
    parser.add_argument("--rounds", type=int, default=4)
    parser.add_argument("--requests", type=int, default=2000, help="requests per route, variant and round")
    args = parser.parse_args()

    results: dict[str, dict[str, list[float]]] = {}
    with tempfile.TemporaryDirectory() as temporary:
        servers: dict[str, Server] = {}
        try:
            for name, repo, env in map(parse_variant, args.variant):
                python = repo / ".venv" / "bin" / "python"
                servers[name] = Server(Path(temporary) / f"data-{name}", env=env, repo=repo,
                                       python=str(python) if python.exists() else sys.executable).start()
                results[name] = {route: [] for route in ROUTES}
            for server in servers.values():  # the start-up work (pools, forkserver preload) is behind them
                wait_warm(server)
            for round_ in range(args.rounds):
                for name in list(servers) if round_ % 2 == 0 else list(reversed(servers)):
                    for route, path in ROUTES.items():
                        results[name][route].append(round(cpu_per_request_us(servers[name], path, args.requests), 1))
        finally:
            for server in servers.values():
                server.stop()
    print(json.dumps({"requests": args.requests, "variants": {
        name: {f"{route}_cpu_us_per_request": {"rounds": values, "median": round(statistics.median(values), 1)}
               for route, values in routes.items()} for name, routes in results.items()}}))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
