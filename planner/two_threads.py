"""Bidirectional A* on two threads: the forward side in the calling thread, the backward side in
a second one, each on its own bucket queue, sharing the state's records (:mod:`planner.search`,
``only``).

Each side publishes, before every expansion, the lower bound of its open keys (its lowest
bucket's ``b·Δ``) and, when it improves, the best path it has met (a cell labelled by both
sides); it stops once its own bound and the other's add up to the lower of the two bests, or
when its own side runs dry, and sets a flag that stops the other. The values read from the
other thread may be stale, never torn (relaxed atomic loads and stores): a stale bound is lower
and a stale best higher than the current ones, so a side only stops later. Neither side's
meeting checks need to see every label the other writes: once both have stopped,
:func:`meeting` takes the best path met from the labels themselves — the least ``g_0 + g_1``
over the cells both sides labelled. docs/planner.md proves that this is the optimum.

Used where it can pay (:func:`wanted`): long plans on buckets, when no other search of this
process is running (the service plans from several threads at once: a second thread per plan
would then only take a core from another plan), the process may run on two cores and the
host's load leaves one idle (on a busy host the scheduler's fair shares give the process no
more CPU for a second thread: measured 1.03-1.25 × the one-thread wall time at load 7-9).
"""

from __future__ import annotations

import os
import threading
import time
from concurrent.futures import ThreadPoolExecutor
from contextlib import contextmanager
from typing import Iterator

import numpy as np
from numba import njit

from planner import search, search_rules
from planner.buckets import slots_grown
from planner.buffers import SearchState
from planner.chains import cells_of, met_path
from planner.search_rules import BLOCK_SHIFT, FULL, RUNNING, SLOTS, STATUS, label_of, seen_in
from planner.seeding import seed

# A plan takes two threads when its start and goal are at least this many cells apart
# (Chebyshev): the second thread's fixed cost — its pool, start and hand-over, 0.45 ms of CPU
# (docs/performance.md, round 9) — is then a few per cent of the plan (a random 256² corner
# to corner: 10 ms on one thread).
MIN_REACH = 256
# ... and while the host's 1-minute load average is below its cores less this (the calling
# process itself counts about 1): a core is idle for the second side.
LOAD_MARGIN = 0.5
# "1" in this environment variable: every search on one thread (read at each search; for a
# process timed like for like against a one-thread baseline, bench/service.py)
THREADS_VARIABLE = "TERREX_PLAN_THREADS"

_lock = threading.Lock()
_running = 0  # searches of this process in progress (planner.methods.grid_search)


@contextmanager
def counted() -> Iterator[int]:
    """Count one search in progress while in the block; yields how many run, this one included."""
    global _running
    with _lock:
        _running += 1
        now = _running
    try:
        yield now
    finally:
        with _lock:
            _running -= 1


def cores() -> int:
    """The CPUs this process may run on."""
    return len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else os.cpu_count() or 1


def load() -> float:
    """The host's 1-minute load average (runnable tasks)."""
    return os.getloadavg()[0]


def wanted(reach: int, running: int) -> bool:
    """Whether a bidirectional bucket search whose start and goal are ``reach`` cells apart
    (Chebyshev) should take two threads, ``running`` searches of this process in progress
    (this one included): long, alone in the process, and a core idle; never with
    :data:`THREADS_VARIABLE` set to 1."""
    if reach < MIN_REACH or running != 1 or os.environ.get(THREADS_VARIABLE) == "1":
        return False
    available = cores()
    return available >= 2 and load() < available - LOAD_MARGIN


@njit(cache=True, nogil=True)
def meeting(rec, blocks, gen, n, best):
    """The best path met by a bidirectional search, into ``best`` (μ, cell, 0): the least
    ``g_0 + g_1`` over the cells both sides labelled (``rec``: side 1 from ``n``). Reads only
    the blocks both sides wrote."""
    for block in range((n >> BLOCK_SHIFT) + 1):
        low = block << BLOCK_SHIFT
        high = min(n, low + (1 << BLOCK_SHIFT))
        if low >= n or blocks[block] != gen:
            continue
        if blocks[(n + low) >> BLOCK_SHIFT] != gen and blocks[(n + high - 1) >> BLOCK_SHIFT] != gen:
            continue
        for v in range(low, high):
            if seen_in(rec[v], gen) and blocks[(n + v) >> BLOCK_SHIFT] == gen and seen_in(rec[n + v], gen):
                through = label_of(rec[v]) + label_of(rec[n + v])
                if through < best[0]:
                    best[0] = through
                    best[1] = v
                    best[2] = 0


def search_both(problem, state: SearchState, start: int, goal: int, queue, budget: int,
                deadline: float | None) -> tuple[np.ndarray, int, int, np.ndarray]:
    """Bidirectional A* (average potential, ``queue`` on buckets, no virtual start) from flat
    ``start`` to ``goal`` on ``state`` (begun, two sides), the sides on two threads, each
    running ``budget`` expansions between looks at the clock (``deadline``, perf_counter
    seconds, or None). Returns the path's ``[K, 2]`` cells (empty if none), the status
    (FOUND, EXHAUSTED, or RUNNING when the deadline passed), the expansions, and ``best``
    (μ, cell, kind)."""
    if not queue.delta > 0.0 or problem.virtual_start:
        raise ValueError("two threads take a bucket queue and no virtual start")
    grid = problem.grid
    n = grid.cell_count
    rules = problem.rules
    gen = state.gen
    rec = state.records[:2 * n]
    heads = state.bucket_heads(queue.ring)
    heads[:] = -1
    pools = [state.hnode, np.empty_like(state.hnode)]
    infos = [np.zeros((2, 5), dtype=np.int64) for _ in range(2)]
    keys = state.hkey  # unused on buckets
    # Each side's heap keys grow with its pool (slots_grown): side 0's pool becomes the state's,
    # and a later heap search on the state takes the pool's half as the keys' (with the keys left
    # short it wrote past their end: heap corruption after a grown two-thread search).
    pool_keys = [keys, keys[:0]]
    for side, info in enumerate(infos):
        info[0, SLOTS] = -1  # each side's own pool: free list head, slots used
        seed(rules, side == 0, side, start, goal, problem.start_term(start), False, gen, rec, state.blocks,
             pools[side], keys, heads, info, problem.heuristic_kind, queue.h_scale, 0.5, 0.5, queue.delta,
             search.NO_MARKS, search.NO_AIMS)
    shared = np.array([-np.inf, -np.inf, np.inf, np.inf, 0.0])
    bests = [np.array([np.inf, -1.0, 0.0]) for _ in range(2)]
    timed_out = [False, False]

    def run(side: int) -> None:
        try:
            while True:
                search.search(rules, search_rules.BOTH, start, goal, False, gen, rec, state.blocks, pools[side], keys,
                              heads, infos[side], problem.heuristic_kind, queue.h_scale, 0.5, 0.5, 0.0, bests[side],
                              budget, queue.delta, search.NO_MARKS, search.NO_AIMS, side, shared)
                status = infos[side][0, STATUS]
                if status == FULL:
                    pools[side], pool_keys[side] = slots_grown(pools[side], pool_keys[side], infos[side][1, SLOTS])
                elif status != RUNNING:
                    return
                elif deadline is not None and time.perf_counter() >= deadline:
                    timed_out[side] = True
                    shared[search_rules.SHARED_STOP] = 1.0
                    return
        except BaseException:
            shared[search_rules.SHARED_STOP] = 1.0  # the other side stops too; raised in the calling thread
            raise

    with ThreadPoolExecutor(1, thread_name_prefix="terrex-plan-backward") as pool:
        backward = pool.submit(run, 1)
        try:
            run(0)
        finally:
            backward.result()
    state.keep_heap(pools[0], pool_keys[0])
    expanded = int(infos[0][0, search_rules.EXPANDED] + infos[1][1, search_rules.EXPANDED])
    best = np.array([np.inf, -1.0, 0.0])
    if any(timed_out):
        return cells_of(np.empty(0, dtype=np.int64), grid.shape[1]), RUNNING, expanded, best
    meeting(rec, state.blocks, gen, n, best)
    if not best[0] < np.inf:
        return cells_of(np.empty(0, dtype=np.int64), grid.shape[1]), search_rules.EXHAUSTED, expanded, best
    path = met_path(rec, n, grid.shape[1], np.int64(best[1]), False, start, goal, False)
    return cells_of(path, grid.shape[1]), search_rules.FOUND, expanded, best
