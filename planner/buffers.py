"""Search state reused across calls: no per-call set-up proportional to the map.

A :class:`SearchState` holds one search direction's arrays for up to ``capacity`` cells. Its
entries are valid only where ``pos`` carries the search's generation (:mod:`planner.search`), so
starting a new search is a counter increment, not a clear; a fresh state's arrays come from the
allocator untouched (``pos`` zeroed lazily by the OS: generation 0 is never used), so only the
pages a search touches become resident.

:func:`acquire` / :func:`release` keep finished states in a small pool for the next call
(thread-safe: the searches release the GIL and the service plans from several threads). The
pool holds at most :data:`POOL_BYTES` of states; a larger state is freed after its search.
"""

from __future__ import annotations

import threading
from contextlib import contextmanager
from typing import Iterator

import numpy as np

# Bytes of (virtual) state the pool keeps between calls: enough for a few concurrent 1024²
# bidirectional searches (2 × 28 MB each); a 4096² state (450 MB) is never kept.
POOL_BYTES = 256 * 2**20

# generations live in the upper half of an int64
_MAX_GEN = 2**31 - 1


class SearchState:
    """Search arrays for ``capacity`` entries — one side of n cells, or two (n = capacity/2):
    ``g`` float64, ``pos`` int64 (generation | heap slot), ``step`` int8, the heaps' ``hnode``
    int32 / ``hkey`` float64, and ``info`` [2, 3] (per side: open list size, expanded, status)."""

    __slots__ = ("capacity", "g", "pos", "step", "hnode", "hkey", "info", "gen", "nbytes")

    def __init__(self, capacity: int):
        self.capacity = int(capacity)
        self.g = np.empty(capacity, dtype=np.float64)
        self.pos = np.zeros(capacity, dtype=np.int64)
        self.step = np.empty(capacity, dtype=np.int8)
        self.hnode = np.empty(capacity, dtype=np.int32)
        self.hkey = np.empty(capacity, dtype=np.float64)
        self.info = np.zeros((2, 3), dtype=np.int64)
        self.gen = 0
        self.nbytes = sum(a.nbytes for a in (self.g, self.pos, self.step, self.hnode, self.hkey))

    def begin(self) -> int:
        """Start a new search on this state; returns its generation (the tag of valid entries)."""
        self.gen += 1
        if self.gen > _MAX_GEN:
            self.pos[:] = 0
            self.gen = 1
        self.info[:] = 0
        return self.gen

    def arrays(self) -> tuple:
        """The ``state`` tuple the kernels take."""
        return self.g, self.pos, self.step, self.hnode, self.hkey, self.info


_lock = threading.Lock()
_pool: list[SearchState] = []


def acquire(cells: int) -> SearchState:
    """A state for ``cells`` cells: the smallest pooled one that fits, else a new one."""
    with _lock:
        fitting = [s for s in _pool if s.capacity >= cells]
        if fitting:
            state = min(fitting, key=lambda s: s.capacity)
            _pool.remove(state)
            return state
    return SearchState(cells)


def release(state: SearchState) -> None:
    """Give a state back for later searches (dropped when the pool would exceed its budget,
    smallest states dropped first to make room for a larger one)."""
    if state.nbytes > POOL_BYTES:
        return
    with _lock:
        _pool.append(state)
        _pool.sort(key=lambda s: s.capacity, reverse=True)
        total = 0
        kept = []
        for s in _pool:
            if total + s.nbytes <= POOL_BYTES:
                kept.append(s)
                total += s.nbytes
        _pool[:] = kept


@contextmanager
def borrowed(capacity: int) -> Iterator[SearchState]:
    """A begun state of at least ``capacity`` entries for one search, given back afterwards."""
    state = acquire(capacity)
    try:
        state.begin()
        yield state
    finally:
        release(state)
