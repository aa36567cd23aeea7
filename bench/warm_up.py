"""A service's start to ``warm``: the wall-clock time, readiness's pending warm-up steps as they
change, and the CPU seconds each process of the service spent by then.

    python bench/warm_up.py [--repo CHECKOUT]

Starts ``terrex serve --no-seed`` on a fresh data folder, polls ``/v2/health/ready`` every
0.2 s until ``warm``, noting when each step of ``warming.pending`` (app/service/warming.py)
first and last appeared, then reads user + system CPU seconds of the service and of every
process below it (``/proc/PID/stat``; the forkserver, its compute and parse workers).
Which CPU a starved start lacks: a serial preload needs its CPU seconds whatever the wall clock.

Prints ONE JSON line.
"""

from __future__ import annotations

import argparse
import json
import sys
import tempfile
import time
from pathlib import Path

import httpx

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from live_server import Server, descendants, process_cpu_seconds  # noqa: E402 - after the sys.path line above


def process_cpu(pid: int) -> tuple[str, float]:
    """(what the process is, its user + system CPU seconds)."""
    text = Path(f"/proc/{pid}/stat").read_text()
    name = text[text.index("(") + 1:text.rindex(")")]
    command = Path(f"/proc/{pid}/cmdline").read_bytes().replace(b"\0", b" ").decode(errors="replace")
    for kind in ("forkserver", "resource_tracker", "spawn_main", "app.cli.main serve"):
        if kind in command:
            name = f"{name} ({kind})"
            break
    return name, process_cpu_seconds(pid)


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--repo", type=Path, default=ROOT, help="the checkout whose service starts")
    parser.add_argument("--timeout", type=float, default=1800.0, help="give up after this many seconds")
    args = parser.parse_args()
    repo = args.repo.resolve()
    python = repo / ".venv" / "bin" / "python"
    with tempfile.TemporaryDirectory() as folder:
        server = Server(Path(folder) / "data", repo=repo, python=str(python) if python.exists() else sys.executable)
        began = time.monotonic()
        server.start()
        up_s = time.monotonic() - began
        steps: dict[str, list[float]] = {}
        try:
            while True:
                ready = httpx.get(server.url("/v2/health/ready"), timeout=60).json()
                now = time.monotonic() - began
                for step in (ready.get("warming") or {}).get("pending", {}):
                    steps.setdefault(step, [now, now])[1] = now
                if ready["warm"] or now > args.timeout:
                    break
                time.sleep(0.2)
            assert server.process is not None
            cpu = [process_cpu(pid) for pid in [server.process.pid, *descendants(server.process.pid)]]
        finally:
            server.stop()
    print(json.dumps({"repo": str(repo), "live_s": round(up_s, 1), "warm_s": round(now, 1), "warm": ready["warm"],
                      "warming_at_end": ready.get("warming"),
                      "steps_seen_s": {name: [round(a, 1), round(b, 1)] for name, (a, b) in steps.items()},
                      "cpu_s": [{"process": name, "cpu_s": round(seconds, 2)} for name, seconds in cpu]}))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
