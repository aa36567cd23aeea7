"""Priority queues for the grid search, tried alone: one Dijkstra / A*, three open lists.

    python bench/plan_queues.py [--size 1024] [--repeat 7]

Prints ONE JSON line. The same compiled one-directional Dijkstra (8-connected, ``cell_sum``,
lazy deletion, a random ``[size, size]`` float32 costmap in [1, 10), corner to corner) runs with
the kernel's open list (:mod:`planner.heap`, an 8-ary heap) and with a **radix heap** on the
keys' float64 bit patterns (monotone for keys >= 0; Ahuja et al. 1990's radix heap as
Dijkstra's keys allow it: a popped key is never below the last one, and an entry goes into the
bucket of the highest bit in which it differs from the last popped key, so it only ever moves
to lower buckets). The runs are interleaved round by round and timed in CPU time
(``time.thread_time``: the machine is shared); each reports its optimum (they must agree),
expansions, pops and, for the radix heap, how often an entry was moved between buckets.
A third run uses **Dinitz's buckets** (width just under the cheapest edge: every entry of the
lowest bucket is final, in any order; exact for Dijkstra, not for A*, whose reduced edge costs
can be 0) — and for A* with its heuristic shrunk to α·c_min, which makes every reduced edge
cost at least (1 − α)·c_min and the buckets of that width exact again (more expansions, a
cheaper queue), beside A* with the full heuristic on the heap. The question it answers: would
either queue make the kernel cheaper on these keys?
"""

from __future__ import annotations

import argparse
import json
import math
import os
import statistics
import sys
import time
from collections.abc import Callable
from pathlib import Path

import numpy as np
from numba import njit

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from planner.heap import pop, push  # noqa: E402 - after the sys.path line above

ALPHAS = (0.5, 0.8, 0.9)
BUCKETS = 65  # bucket 0: keys equal to the last popped one; bucket b: highest differing bit b - 1


@njit(cache=True, nogil=True)
def _bucket(bits, last):
    """The bit length of ``bits ^ last`` (0 when equal): the exponent of its float value, less
    one where rounding to 53 bits carried it to the next power of two."""
    x = bits ^ last
    if x == 0:
        return 0
    b = math.frexp(float(x))[1]
    if (x >> np.uint64(b - 1)) == 0:
        b -= 1
    return b


@njit(cache=True, nogil=True, inline="always")
def _h(v, goal, width, h_scale):
    """``h_scale`` × the Chebyshev distance to the goal (cell_sum, 8-connected: a move costs a cell)."""
    return h_scale * max(abs(v // width - goal // width), abs(v % width - goal % width))


STALE, GOAL = -1, -2


@njit(cache=True, nogil=True, inline="always")
def _expand(cost, width, g, closed, u, goal, h_scale, out_node, out_key, counts):
    """Expand the popped ``u`` (``counts``: pops, expansions): :data:`STALE` if it was closed
    already, :data:`GOAL` if it is the goal; else close it, relax its 8 moves (a move costs the
    cell entered), put the improved cells and their keys ``g + h`` into ``out_node`` /
    ``out_key`` and return how many."""
    counts[0] += 1
    if closed[u]:
        return STALE
    closed[u] = True
    counts[1] += 1
    if u == goal:
        return GOAL
    height = cost.size // width
    r, c = u // width, u % width
    count = 0
    for dr in range(-1, 2):
        for dc in range(-1, 2):
            nr, nc = r + dr, c + dc
            if (dr == 0 and dc == 0) or nr < 0 or nc < 0 or nr >= height or nc >= width:
                continue
            v = nr * width + nc
            new = g[u] + np.float64(cost[v])
            if new < g[v]:
                g[v] = new
                out_node[count] = v
                out_key[count] = new + _h(v, goal, width, h_scale)
                count += 1
    return count


@njit(cache=True, nogil=True)
def search_heap(cost, width, start, goal, h_scale):
    """A* (Dijkstra when ``h_scale`` is 0) with the kernel's 8-ary heap; (cost, expanded, pops)."""
    g = np.full(cost.size, np.inf)
    closed = np.zeros(cost.size, dtype=np.bool_)
    hnode = np.empty(1 << 20, dtype=np.int32)
    hkey = np.empty(1 << 20, dtype=np.float64)
    out_node, out_key = np.empty(8, dtype=np.int32), np.empty(8)
    g[start] = np.float64(cost[start])
    size = push(hnode, hkey, 0, 0, start, g[start] + _h(start, goal, width, h_scale))
    counts = np.zeros(2, dtype=np.int64)
    while size > 0:
        u, size = pop(hnode, hkey, 0, size)
        count = _expand(cost, width, g, closed, u, goal, h_scale, out_node, out_key, counts)
        if count == GOAL:
            return g[u], counts[1], counts[0]
        for i in range(count):
            if size == hnode.size:
                hnode = np.concatenate((hnode, hnode))
                hkey = np.concatenate((hkey, hkey))
            size = push(hnode, hkey, 0, size, out_node[i], out_key[i])
    return np.inf, counts[1], counts[0]


@njit(cache=True, nogil=True)
def search_radix(cost, width, start, goal, h_scale):
    """A* (Dijkstra when ``h_scale`` is 0) with a radix heap on the keys' float64 bit patterns
    (monotone for keys >= 0 under a consistent heuristic): an entry sits in the bucket of the
    highest bit in which it differs from the last popped key and only ever moves to lower
    buckets; (cost, expanded, pops, moves between buckets)."""
    g = np.full(cost.size, np.inf)
    closed = np.zeros(cost.size, dtype=np.bool_)
    cap = 1 << 14
    bnode = np.empty((BUCKETS, cap), dtype=np.int32)
    bkey = np.empty((BUCKETS, cap), dtype=np.float64)
    bsize = np.zeros(BUCKETS, dtype=np.int64)
    out_node, out_key = np.empty(8, dtype=np.int32), np.empty(8)
    scratch = np.empty(1, dtype=np.float64)
    as_bits = scratch.view(np.uint64)
    g[start] = np.float64(cost[start])
    scratch[0] = g[start] + _h(start, goal, width, h_scale)
    last = as_bits[0]
    bnode[0, 0], bkey[0, 0], bsize[0] = start, scratch[0], 1
    total = 1
    counts = np.zeros(2, dtype=np.int64)
    moves = 0
    while total > 0:
        if bsize[0] == 0:
            i = 1
            while bsize[i] == 0:
                i += 1
            low = bkey[i, 0]
            for j in range(1, bsize[i]):
                low = min(low, bkey[i, j])
            scratch[0] = low
            last = as_bits[0]
            for j in range(bsize[i]):
                scratch[0] = bkey[i, j]
                b = _bucket(as_bits[0], last)
                bnode[b, bsize[b]] = bnode[i, j]
                bkey[b, bsize[b]] = bkey[i, j]
                bsize[b] += 1
            moves += bsize[i]
            bsize[i] = 0
        bsize[0] -= 1
        total -= 1
        u = bnode[0, bsize[0]]
        count = _expand(cost, width, g, closed, u, goal, h_scale, out_node, out_key, counts)
        if count == GOAL:
            return g[u], counts[1], counts[0], moves
        for i in range(count):
            scratch[0] = out_key[i]
            b = _bucket(as_bits[0], last)
            if bsize[b] == cap:  # every bucket twice as long
                wider_node = np.empty((BUCKETS, 2 * cap), dtype=np.int32)
                wider_key = np.empty((BUCKETS, 2 * cap), dtype=np.float64)
                wider_node[:, :cap] = bnode
                wider_key[:, :cap] = bkey
                bnode, bkey, cap = wider_node, wider_key, 2 * cap
            bnode[b, bsize[b]] = out_node[i]
            bkey[b, bsize[b]] = out_key[i]
            bsize[b] += 1
            total += 1
    return np.inf, counts[1], counts[0], moves


@njit(cache=True, nogil=True)
def search_buckets(cost, width, start, goal, h_scale, low, high):
    """A* (Dijkstra when ``h_scale`` is 0) with Dinitz's buckets: bucket k holds keys in
    [k·Δ, (k + 1)·Δ), Δ just under the cheapest *reduced* edge ``low − h_scale`` (an edge costs
    at least ``low``, the heuristic changes by at most ``h_scale`` a move), in a ring of
    ⌈(high + h_scale)/Δ⌉ + 2 buckets (``high``: the dearest edge). No edge leads from a key in
    bucket k to one in k, so every entry of the lowest non-empty bucket is final when it is
    reached, in any order (here last in, first out); (cost, expanded, pops)."""
    g = np.full(cost.size, np.inf)
    closed = np.zeros(cost.size, dtype=np.bool_)
    delta = (low - h_scale) * (1.0 - 1e-9)
    ring = int(math.ceil((high + h_scale) / delta)) + 2
    cap = 1 << 12
    bnode = np.empty((ring, cap), dtype=np.int32)
    bsize = np.zeros(ring, dtype=np.int64)
    out_node, out_key = np.empty(8, dtype=np.int32), np.empty(8)
    g[start] = np.float64(cost[start])
    current = int((g[start] + _h(start, goal, width, h_scale)) / delta)
    bnode[current % ring, 0], bsize[current % ring] = start, 1
    total = 1
    counts = np.zeros(2, dtype=np.int64)
    while total > 0:
        slot = current % ring
        if bsize[slot] == 0:
            current += 1
            continue
        bsize[slot] -= 1
        total -= 1
        u = bnode[slot, bsize[slot]]
        count = _expand(cost, width, g, closed, u, goal, h_scale, out_node, out_key, counts)
        if count == GOAL:
            return g[u], counts[1], counts[0]
        for i in range(count):
            b = int(out_key[i] / delta) % ring
            if bsize[b] == cap:
                wider = np.empty((ring, 2 * cap), dtype=np.int32)
                wider[:, :cap] = bnode
                bnode, cap = wider, 2 * cap
            bnode[b, bsize[b]] = out_node[i]
            bsize[b] += 1
            total += 1
    return np.inf, counts[1], counts[0]


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--size", type=int, default=1024)
    parser.add_argument("--repeat", type=int, default=7)
    args = parser.parse_args()
    cost = np.random.default_rng(0).uniform(1.0, 10.0, size=(args.size, args.size)).astype(np.float32).reshape(-1)
    goal = cost.size - 1
    low, high = float(cost.min()), float(cost.max())
    scale = low * (1.0 - 1e-12)  # A*'s heuristic scale, as the kernel's (c_min, shrunk against rounding)
    def shrunk(alpha: float) -> Callable[[], tuple]:
        """A* with its heuristic shrunk to alpha·c_min, on buckets of (1 − alpha)·c_min."""
        return lambda: search_buckets(cost, args.size, 0, goal, alpha * low, low, high)

    runs: dict[str, Callable[[], tuple]] = {
        "dijkstra_heap8": lambda: search_heap(cost, args.size, 0, goal, 0.0),
        "dijkstra_radix": lambda: search_radix(cost, args.size, 0, goal, 0.0),
        "dijkstra_buckets": lambda: search_buckets(cost, args.size, 0, goal, 0.0, low, high),
        "astar_heap8": lambda: search_heap(cost, args.size, 0, goal, scale),
        **{f"astar_buckets_{alpha:g}": shrunk(alpha) for alpha in ALPHAS}}
    for fn in runs.values():
        fn()  # compile / load
    cpu: dict = {name: [] for name in runs}
    results = {}
    load = os.getloadavg()
    for _ in range(args.repeat):
        for name, fn in runs.items():
            began = time.thread_time()
            results[name] = fn()
            cpu[name].append(time.thread_time() - began)
    seconds = {name: statistics.median(times) for name, times in cpu.items()}
    reference = results["dijkstra_heap8"][0]
    print(json.dumps({
        "size": args.size, "cpu_seconds": seconds,
        "over_heap8": {name: seconds[name] / seconds[name.split("_")[0] + "_heap8"] for name in runs},
        "cost": {name: float(result[0]) for name, result in results.items()},
        "same_optimum": all(abs(reference - result[0]) <= 1e-12 * reference for result in results.values()),
        "expanded": {name: int(result[1]) for name, result in results.items()},
        "pops": {name: int(result[2]) for name, result in results.items()},
        "radix_moves_per_pop": results["dijkstra_radix"][3] / results["dijkstra_radix"][2],
        "load_average": load, "load_average_end": os.getloadavg()}))


if __name__ == "__main__":
    main()
