"""Worker processes forked from the process's one multiprocessing forkserver.

The training pools (experiments, ensembles, transfer candidates) and the service's parse and
compute workers fork their processes from it. The forkserver imports what its users ask for
once, at its start; a worker is then a fork of a process that already imported torch (a
fraction of a CPU-second) instead of a fresh interpreter importing it (4–5 CPU-seconds each on
the 2-core test machine, measured in docs/testing.md). A process has one forkserver, started by
its first pool: modules asked for after that are imported by each worker itself, as a spawned
worker would. A forked worker sees the environment of the moment the forkserver started, and
the current ``sys.path`` and working directory (multiprocessing sends those with each task).
"""

from __future__ import annotations

import multiprocessing
from multiprocessing.context import BaseContext

_PRELOAD: list[str] = []

# What a training worker imports: torch and the modules its tasks run (scipy and h5py with them).
TRAINING_PRELOAD = ("torch", "costmodel.learn.fit", "costmodel.learn.training", "costmodel.experiments.tasks")


def preload_in_forkserver(modules: tuple[str, ...]) -> None:
    """Have the forkserver import ``modules`` at its start (call this before its first child),
    beside what other users of it asked for."""
    for module in modules:
        if module not in _PRELOAD:
            _PRELOAD.append(module)
    multiprocessing.get_context("forkserver").set_forkserver_preload(list(_PRELOAD))


def forkserver_context(preload: tuple[str, ...] = ()) -> BaseContext:
    """The forkserver's multiprocessing context, ``preload`` added to what it imports first."""
    preload_in_forkserver(preload)
    return multiprocessing.get_context("forkserver")
