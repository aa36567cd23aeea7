"""Session fixtures' files made once per run, not once per pytest-xdist worker.

Under xdist each worker is its own session, so a session fixture ran in each: the two small
trained models and the simulated runs (``tests/conftest.py``) cost ~12 CPU-s per worker, at half a
core beside two busy loops ~25 s of each worker's wall. Their files are deterministic and only
read, so the first worker to need them makes them in the run's shared temporary folder (the
parent of every worker's ``basetemp``) under a file lock, and the others read what it wrote.
Without xdist the fixture's own temporary folder is used, as before.
"""

from __future__ import annotations

import json
import os
from collections.abc import Callable
from typing import Any
from pathlib import Path

import pytest
from filelock import FileLock

DONE = "made.json"  # written last: a folder without it was not finished (a worker killed mid-way)


def made_once(tmp_path_factory: pytest.TempPathFactory, name: str, make: Callable[[Path], Any]) -> Any:
    """``make(folder)``'s JSON-able result (paths as strings or nested lists/dicts of them), made
    once for the whole run: by this worker, or read back from the worker that made it first.
    ``make`` writes only under ``folder`` and returns the same result from the same inputs."""
    if not os.environ.get("PYTEST_XDIST_WORKER"):
        return make(tmp_path_factory.mktemp(name))
    shared = tmp_path_factory.getbasetemp().parent
    folder, done = shared / name, shared / name / DONE
    with FileLock(str(shared / f"{name}.lock")):
        if not done.exists():
            folder.mkdir(exist_ok=True)
            done.write_text(json.dumps(make(folder)))
        return json.loads(done.read_text())
