"""Where independent trainings inside one call run: the training map.

Some calls train several models that do not depend on each other — the cross-validation
candidates of ``transfer(frozen="auto")`` (direct, T0, T4, T8 on fold 0, then two per further
fold), the members of an ensemble. They hand them to :func:`training_map`'s ``map``: by default this process trains
them one after another (:class:`Sequential`); a caller that has a cluster installs another
map for the duration of a block (:func:`use_training_map`; ``costmodel.learn.ray_support.RayMap``
runs each training as a Ray task). Every training seeds itself, so the models are the same
whichever map trains them (tested bit for bit). :class:`ProcessMap` trains them in worker
processes of this machine forked from its forkserver (costmodel/core/processes.py; what ``terrex
transfer --workers`` installs).
"""

from __future__ import annotations

import ctypes
import signal
import sys
from collections.abc import Callable, Iterator, Sequence
from concurrent.futures import ProcessPoolExecutor, as_completed
from contextlib import contextmanager
from contextvars import ContextVar
from typing import Protocol, TypeVar

from costmodel.core.processes import TRAINING_PRELOAD, forkserver_context

S = TypeVar("S")
T = TypeVar("T")
R = TypeVar("R")


class TrainingMap(Protocol):
    """``map(fn, shared, items, on_done)`` → ``[fn(shared, item) for item in items]``, in the
    order of ``items``; ``on_done(index, result)`` is called as each one finishes (in finishing
    order). ``parallel``: whether several run at once (then a training's per-epoch progress
    would interleave with the others', so callers report finished trainings instead)."""

    parallel: bool

    def map(self, fn: Callable[[S, T], R], shared: S, items: Sequence[T],
            on_done: Callable[[int, R], None] | None = None) -> list[R]: ...


class Sequential:
    """One after another, in this process (the default)."""

    parallel = False

    def map(self, fn: Callable[[S, T], R], shared: S, items: Sequence[T],
            on_done: Callable[[int, R], None] | None = None) -> list[R]:
        results = []
        for index, item in enumerate(items):
            results.append(fn(shared, item))
            if on_done is not None:
                on_done(index, results[-1])
        return results


def init_training_process() -> None:
    """Set up a worker process that trains: one torch thread (the network is small and a
    shared machine's cores stall thread barriers, ``costmodel.learn.fit``), and, on Linux, to
    be killed when its parent ends — the forkserver, which ends with the process that started it
    (no training left running for nobody)."""
    import torch

    torch.set_num_threads(1)
    torch.set_num_interop_threads(1)
    if sys.platform.startswith("linux"):
        try:
            ctypes.CDLL("libc.so.6", use_errno=True).prctl(1, signal.SIGKILL)  # PR_SET_PDEATHSIG
        except OSError:
            pass


class ProcessMap:
    """Trainings in ``workers`` processes of this machine forked from its forkserver
    (:func:`init_training_process`): on two cores two at a time take about half the wall time
    of one after another."""

    parallel = True

    def __init__(self, workers: int) -> None:
        self.workers = workers

    def map(self, fn: Callable[[S, T], R], shared: S, items: Sequence[T],
            on_done: Callable[[int, R], None] | None = None) -> list[R]:
        with ProcessPoolExecutor(max_workers=min(self.workers, len(items)),
                                 mp_context=forkserver_context(TRAINING_PRELOAD),
                                 initializer=init_training_process) as pool:
            futures = {pool.submit(fn, shared, item): index for index, item in enumerate(items)}
            results: list = [None] * len(items)
            for future in as_completed(futures):
                index = futures[future]
                results[index] = future.result()
                if on_done is not None:
                    on_done(index, results[index])
        return results


_CURRENT: ContextVar[TrainingMap] = ContextVar("terrex_training_map", default=Sequential())  # noqa: B039 - Sequential holds no state


def training_map() -> TrainingMap:
    """The training map in force here (:class:`Sequential` unless a caller installed another)."""
    return _CURRENT.get()


@contextmanager
def use_training_map(mapper: TrainingMap) -> Iterator[TrainingMap]:
    """Train through ``mapper`` inside the block."""
    token = _CURRENT.set(mapper)
    try:
        yield mapper
    finally:
        _CURRENT.reset(token)
