"""torch's process-wide settings as the scoring and training code use them: the device asked
for (:func:`torch_device`), the intra-op thread count held for a block (:func:`torch_threads`),
and independent single-threaded tasks over that many Python threads (:func:`map_single_threaded`:
a whole-map costmap's tiles, an ensemble's members)."""

from __future__ import annotations

import threading
from collections.abc import Callable, Iterator, Sequence
from concurrent.futures import ThreadPoolExecutor
from contextlib import contextmanager
from typing import TypeVar

import torch

from costmodel.core.errors import ModelError

_THREADS = threading.RLock()
T = TypeVar("T")


def torch_device(name: str | None) -> torch.device:
    """``name`` as a torch device that is present here (default the CPU); ModelError otherwise."""
    try:
        device = torch.device(name or "cpu")
    except (RuntimeError, TypeError):
        raise ModelError(f"unknown torch device {name!r} (e.g. cpu, cuda, cuda:1)") from None
    if device.type == "cuda" and not torch.cuda.is_available():
        raise ModelError(f"device {name!r} asked for, but this torch build or machine has no CUDA GPU")
    if device.type not in ("cpu", "cuda"):
        raise ModelError(f"device {name!r} is not supported (cpu or cuda)")
    return device


def map_single_threaded(function: Callable[[T], None], tasks: Sequence[T]) -> None:
    """Call ``function`` on every task, spread over torch's thread count as Python threads,
    each running torch single-threaded (torch ops release the GIL).

    Scoring is many short ops; with an intra-op thread team every op ends in a barrier, and on
    a machine shared with other work a barrier waits for whichever thread was descheduled —
    measured on the 2-core VM under load: 2.4 s for a 1024² map with 2 intra-op threads, 0.5 s
    with independent single-threaded tiles. torch's thread count is process-wide, so
    concurrent callers are serialised by a lock and the count is restored on the way out.

    Each worker sets its own OpenMP count to one as it starts: the count is per thread, and a
    fresh thread's oneDNN calls took OpenMP's default (a team of all cores, whose threads then
    spin between calls) until an ATen op of its own lowered it — measured on a 512² costmap
    right after a 2-thread matmul, as ``bench/costmap.py`` times it: 0.94 × the CPU and the
    wall time with the workers pinned (docs/performance.md, round 12)."""
    with torch_threads(1) as workers:
        if workers == 1 or len(tasks) == 1:
            for task in tasks:
                function(task)
        else:
            with ThreadPoolExecutor(workers, initializer=torch.set_num_threads, initargs=(1,)) as pool:
                list(pool.map(function, tasks))


@contextmanager
def torch_threads(count: int | None) -> Iterator[int]:
    """Run torch with ``count`` intra-op threads inside (None: as it is); yields the count it
    had before. torch's setting is process-wide: callers are serialised by a lock, and the
    setting is restored on the way out."""
    with _THREADS:
        before = torch.get_num_threads()
        if count is not None:
            torch.set_num_threads(count)
        try:
            yield before
        finally:
            torch.set_num_threads(before)
