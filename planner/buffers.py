"""Search state reused across calls: no per-call set-up proportional to the map.

A :class:`SearchState` holds one search direction's arrays for up to ``capacity`` cells. Its
records are valid only where their mark carries the search's generation (:mod:`planner.search`),
so starting a new search is a counter increment, not a clear (once every 7 searches — the mark
has 3 generation bits — a clear of the blocks of records those searches wrote, which the block
flags tell); a fresh state's arrays come from the allocator untouched (zeroed lazily by the
OS: generation 0 is never used), so only the pages a search touches become resident.

:func:`acquire` / :func:`release` keep finished states in a small pool for the next call
(thread-safe: the searches release the GIL and the service plans from several threads). The
pool holds at most :data:`POOL_BYTES` of states; a larger state is freed after its search.
"""

from __future__ import annotations

import mmap
import threading
from contextlib import contextmanager
from typing import Iterator

import numpy as np

from numba import njit

from planner import search_rules

HUGE_PAGE_BYTES = 2 * 2**20

# Bytes of (virtual) state the pool keeps between calls: enough for several concurrent 1024²
# bidirectional searches (17 MB each); a 4096² one (about 270 MB) is not kept.
POOL_BYTES = 256 * 2**20



class SearchState:
    """Search arrays for ``capacity`` cells — one side of n cells, or two (n = capacity/2):
    one int64 ``records`` entry per cell (label and mark, :mod:`planner.search_rules`) and a
    ``blocks`` flag per block of them (:mod:`planner.search`), the open
    lists' ``hnode`` int32 / ``hkey`` float64 (two halves, grown by the kernel when full; with a
    bucket queue ``hnode`` is its pool of slots, :mod:`planner.buckets`), the buckets' ``heads``
    and ``info`` [2, 5] (per side: open list size, expanded, status, lowest bucket, pool)."""

    __slots__ = ("capacity", "records", "blocks", "hnode", "hkey", "heads", "info", "gen")

    def __init__(self, capacity: int):
        self.capacity = int(capacity)
        self.records = _lazy_array(capacity, np.int64)
        self.blocks = np.zeros((self.capacity >> search_rules.BLOCK_SHIFT) + 1, dtype=np.uint8)
        heap = max(64, capacity // 128)
        self.hnode = np.empty(2 * heap, dtype=np.int32)
        self.hkey = np.empty(2 * heap, dtype=np.float64)
        self.heads = np.empty(0, dtype=np.int32)
        self.info = np.zeros((2, 5), dtype=np.int64)
        self.gen = 0

    @property
    def nbytes(self) -> int:
        return self.records.nbytes + self.blocks.nbytes + self.hnode.nbytes + self.hkey.nbytes

    def begin(self) -> int:
        """Start a new search on this state; returns its generation (the mark of valid records)."""
        self.gen += 1
        if self.gen > search_rules.MAX_GEN:
            clear_blocks(self.records, self.blocks, search_rules.BLOCK_SHIFT)
            self.gen = 1
        self.info.fill(0)
        return self.gen

    def bucket_heads(self, ring: int) -> np.ndarray:
        """Both sides' bucket heads for a ring of ``ring`` buckets (``[2·ring]``; the kernel
        empties them when it opens a search)."""
        if self.heads.size < 2 * ring:
            self.heads = np.empty(2 * ring, dtype=np.int32)
        return self.heads[:2 * ring]

    def keep_heap(self, hnode: np.ndarray, hkey: np.ndarray) -> None:
        """Keep the open lists' arrays a kernel returned (it grows them when they fill up); of
        one size, as the heap kernel takes each one's halves to be the same."""
        if hnode.size != hkey.size:
            raise ValueError(f"open lists of {hnode.size} nodes and {hkey.size} keys")
        self.hnode, self.hkey = hnode, hkey


def _lazy_array(size: int, dtype) -> np.ndarray:
    """A zeroed array whose pages become resident only where written, in small pages: numpy
    asks the OS for huge pages for large arrays, and a search that touches a scattered part of
    a large map would then hold whole 2 MB pages for a few cells each."""
    nbytes = max(int(size) * np.dtype(dtype).itemsize, 1)
    if nbytes < HUGE_PAGE_BYTES:
        return np.zeros(size, dtype=dtype)
    region = mmap.mmap(-1, nbytes)
    region.madvise(mmap.MADV_NOHUGEPAGE)
    return np.frombuffer(region, dtype=dtype, count=size)


@njit(cache=True, nogil=True)
def clear_blocks(records, blocks, shift):
    """Zero the blocks of ``2**shift`` records whose flag is set, and the flags: only what the
    searches since the last clear wrote (a 1024² open-terrain plan writes a few hundred blocks)."""
    for b in range(blocks.size):
        if blocks[b] != 0:
            records[b << shift:(b + 1) << shift] = 0
            blocks[b] = 0


_lock = threading.Lock()
_pool: list[SearchState] = []


def acquire(cells: int) -> SearchState:
    """A state for ``cells`` cells: the smallest pooled one that fits, else a new one."""
    with _lock:
        for at in range(len(_pool) - 1, -1, -1):  # the pool is sorted by capacity, largest first
            if _pool[at].capacity >= cells:
                return _pool.pop(at)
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
