"""The parse pool without a server: a worker that dies while it starts is followed by another
while an upload waits for it (it once left the upload waiting START_TIMEOUT_S, 120 s, and every
later upload of a one-worker pool behind it).

The pool runs in a child Python process: its workers' forkserver ends with that process."""

from __future__ import annotations

import json
import subprocess
import sys
import textwrap
from pathlib import Path

from tests.testkit import hostile_uploads as hu
from tests.testkit.timing import loaded_limit

REPO = Path(__file__).resolve().parents[3]
# the first worker is killed before it could say it is ready; the upload must still be read
SCENARIO = textwrap.dedent("""
    import asyncio, json, sys, time
    from pathlib import Path
    from app.service import parse_pool
    from app.service.parse_pool import ParseLimits, ParsePool
    from app.service.parse_tasks import describe_dataset

    started, real = [], parse_pool._Worker

    def killed_first(limits):
        worker = real(limits)
        if not started:
            worker.kill()
        started.append(worker)
        return worker

    parse_pool._Worker = killed_first

    async def upload():
        pool = ParsePool(1, 1, ParseLimits())
        try:
            began = time.monotonic()
            # (a generous bound that only catches the wait for START_TIMEOUT_S: a worker's start
            # imports the readers, seconds on a loaded machine)
            found = await asyncio.wait_for(pool.run(None, describe_dataset, Path(sys.argv[1]), "run.h5", what="run.h5"), 90)
            return found, time.monotonic() - began
        finally:
            pool.shutdown()

    found, seconds = asyncio.run(upload())
    print(json.dumps({"robot": found["robot"], "workers": len(started), "seconds": seconds}))
""")


def test_a_worker_killed_while_it_starts_is_followed_by_another(tmp_path):
    path = hu.run_file(tmp_path / "run.h5")
    done = subprocess.run([sys.executable, "-c", SCENARIO, str(path)], cwd=REPO, capture_output=True, text=True,
                          timeout=loaded_limit(300))
    assert done.returncode == 0, done.stderr[-2000:]
    outcome = json.loads(done.stdout.strip().splitlines()[-1])
    assert outcome["robot"] == "spot" and outcome["workers"] == 2, outcome
