"""The service's process pool ends its worker processes: on an orderly shutdown, and by
itself when the service that started them was killed (no orphans waiting for work forever)."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import textwrap
from pathlib import Path

from app.service.work import WorkPool
from tests.testkit.processes import alive
from tests.testkit.timing import loaded_limit
from tests.testkit.waiting import wait_until

REPO = Path(__file__).resolve().parents[3]


def test_shutdown_ends_the_worker_processes():
    pool = WorkPool("ompl", 2, 2, 1, processes=True)
    workers = {pool.submit(os.getpid)[0].result(timeout=loaded_limit(120)) for _ in range(4)}
    assert workers and os.getpid() not in workers
    pool.shutdown()
    assert not any(alive(pid) for pid in workers)


def test_workers_of_a_killed_service_exit_by_themselves(tmp_path):
    script = tmp_path / "service.py"
    script.write_text(textwrap.dedent("""
        import os, signal
        from app.service.work import WorkPool
        if __name__ == "__main__":
            pool = WorkPool("ompl", 2, 2, 1, processes=True)
            print(pool.submit(os.getpid)[0].result(timeout=120), flush=True)
            os.kill(os.getpid(), signal.SIGKILL)
    """))
    service = subprocess.run([sys.executable, str(script)], cwd=REPO, capture_output=True, text=True, timeout=loaded_limit(180))
    assert service.returncode == -signal.SIGKILL, service.stderr
    worker = int(service.stdout.split()[0])
    wait_until(lambda: not alive(worker), loaded_limit(30), f"the killed service's worker {worker} to exit")
