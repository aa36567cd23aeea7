"""A test process that is killed takes its servers with it (issue 27, no leftovers): an xdist
worker ended by a signal left its ``terrex serve`` children running under init."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
from pathlib import Path

from tests.testkit.processes import alive
from tests.testkit.timing import loaded_limit
from tests.testkit.waiting import wait_until

ROOT = Path(__file__).resolve().parents[3]
STARTS_A_SERVER = """
import sys, time
from pathlib import Path
from tests.testkit.service import Server
server = Server(Path(sys.argv[1]), warm_up=False).start()  # (killed at once: no planner to load)
print(server.process.pid, flush=True)
time.sleep(600)
"""


def test_a_killed_test_process_takes_its_server_with_it(tmp_path):
    parent = subprocess.Popen([sys.executable, "-c", STARTS_A_SERVER, str(tmp_path / "data")], cwd=ROOT,
                              stdout=subprocess.PIPE, text=True)
    try:
        server_pid = int(parent.stdout.readline())
        assert alive(server_pid)
        os.kill(parent.pid, signal.SIGKILL)
        parent.wait()
        wait_until(lambda: not alive(server_pid), timeout_s=loaded_limit(60), what="the server to end with its parent")
    finally:
        if parent.poll() is None:
            parent.kill()
            parent.wait()
