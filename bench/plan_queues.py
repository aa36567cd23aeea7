"""Priority queues for the grid search, tried alone: one Dijkstra, two open lists.

    python bench/plan_queues.py [--size 1024] [--repeat 7]

Prints ONE JSON line. The same compiled one-directional Dijkstra (8-connected, ``cell_sum``,
lazy deletion, a random ``[size, size]`` float32 costmap in [1, 10), corner to corner) runs with
the kernel's open list (:mod:`planner.heap`, an 8-ary heap) and with a **radix heap** on the
keys' float64 bit patterns (monotone for keys >= 0; Ahuja et al. 1990's radix heap as
Dijkstra's keys allow it: a popped key is never below the last one, and an entry goes into the
bucket of the highest bit in which it differs from the last popped key, so it only ever moves
to lower buckets). The two runs are interleaved round by round and timed in CPU time
(``time.thread_time``: the machine is shared); each reports its optimum (they must agree),
expansions, pops and, for the radix heap, how often an entry was moved between buckets.
A third run uses **Dinitz's buckets** (width just under the cheapest edge: every entry of the
lowest bucket is final, in any order; exact for Dijkstra, not for A*, whose reduced edge costs
can be 0). The question it answers: would either make the kernel's queue cheaper on these keys?
"""

from __future__ import annotations

import argparse
import json
import math
import os
import statistics
import sys
import time
from pathlib import Path

import numpy as np
from numba import njit

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from planner.heap import pop, push  # noqa: E402 - after the sys.path line above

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


@njit(cache=True, nogil=True)
def dijkstra_heap(cost, width, start, goal):
    """Dijkstra with the kernel's 8-ary heap; (cost, expanded, pops)."""
    n = cost.size
    height = n // width
    g = np.full(n, np.inf)
    closed = np.zeros(n, dtype=np.bool_)
    hnode = np.empty(1 << 20, dtype=np.int32)
    hkey = np.empty(1 << 20, dtype=np.float64)
    g[start] = np.float64(cost[start])
    size = push(hnode, hkey, 0, 0, start, g[start])
    expanded = pops = 0
    while size > 0:
        u, size = pop(hnode, hkey, 0, size)
        pops += 1
        if closed[u]:
            continue
        closed[u] = True
        expanded += 1
        if u == goal:
            return g[u], expanded, pops
        r, c = u // width, u % width
        for dr in range(-1, 2):
            for dc in range(-1, 2):
                nr, nc = r + dr, c + dc
                if (dr == 0 and dc == 0) or nr < 0 or nc < 0 or nr >= height or nc >= width:
                    continue
                v = nr * width + nc
                new = g[u] + np.float64(cost[v])
                if new < g[v]:
                    g[v] = new
                    if size == hnode.size:
                        hnode = np.concatenate((hnode, hnode))
                        hkey = np.concatenate((hkey, hkey))
                    size = push(hnode, hkey, 0, size, v, new)
    return np.inf, expanded, pops


@njit(cache=True, nogil=True)
def dijkstra_radix(cost, width, start, goal):
    """Dijkstra with a radix heap on the keys' bit patterns; (cost, expanded, pops, moves)."""
    n = cost.size
    height = n // width
    g = np.full(n, np.inf)
    closed = np.zeros(n, dtype=np.bool_)
    cap = 1 << 14
    bnode = np.empty((BUCKETS, cap), dtype=np.int32)
    bkey = np.empty((BUCKETS, cap), dtype=np.float64)
    bsize = np.zeros(BUCKETS, dtype=np.int64)
    scratch = np.empty(1, dtype=np.float64)
    as_bits = scratch.view(np.uint64)
    g[start] = np.float64(cost[start])
    scratch[0] = g[start]
    last = as_bits[0]
    bnode[0, 0], bkey[0, 0], bsize[0] = start, g[start], 1
    total = 1
    expanded = pops = moves = 0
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
        pops += 1
        if closed[u]:
            continue
        closed[u] = True
        expanded += 1
        if u == goal:
            return g[u], expanded, pops, moves
        r, c = u // width, u % width
        for dr in range(-1, 2):
            for dc in range(-1, 2):
                nr, nc = r + dr, c + dc
                if (dr == 0 and dc == 0) or nr < 0 or nc < 0 or nr >= height or nc >= width:
                    continue
                v = nr * width + nc
                new = g[u] + np.float64(cost[v])
                if new < g[v]:
                    g[v] = new
                    scratch[0] = new
                    b = _bucket(as_bits[0], last)
                    if bsize[b] == cap:  # every bucket twice as long
                        wider_node = np.empty((BUCKETS, 2 * cap), dtype=np.int32)
                        wider_key = np.empty((BUCKETS, 2 * cap), dtype=np.float64)
                        wider_node[:, :cap] = bnode
                        wider_key[:, :cap] = bkey
                        bnode, bkey, cap = wider_node, wider_key, 2 * cap
                    bnode[b, bsize[b]] = v
                    bkey[b, bsize[b]] = new
                    bsize[b] += 1
                    total += 1
    return np.inf, expanded, pops, moves


@njit(cache=True, nogil=True)
def dijkstra_buckets(cost, width, start, goal, low, high):
    """Dijkstra with Dinitz's buckets: bucket k holds keys in [k·Δ, (k + 1)·Δ), Δ just under the
    cheapest edge ``low``, in a ring of ⌈high/Δ⌉ + 2 buckets (``high``: the dearest edge). No
    edge leads from a key in bucket k to one in k, so every entry of the lowest non-empty bucket
    is final when it is reached, in any order (here last in, first out); (cost, expanded, pops)."""
    n = cost.size
    height = n // width
    g = np.full(n, np.inf)
    closed = np.zeros(n, dtype=np.bool_)
    delta = low * (1.0 - 1e-9)
    ring = int(math.ceil(high / delta)) + 2
    cap = 1 << 12
    bnode = np.empty((ring, cap), dtype=np.int32)
    bsize = np.zeros(ring, dtype=np.int64)
    g[start] = np.float64(cost[start])
    current = int(g[start] / delta)
    bnode[current % ring, 0], bsize[current % ring] = start, 1
    total = 1
    expanded = pops = 0
    while total > 0:
        slot = current % ring
        if bsize[slot] == 0:
            current += 1
            continue
        bsize[slot] -= 1
        total -= 1
        u = bnode[slot, bsize[slot]]
        pops += 1
        if closed[u]:
            continue
        closed[u] = True
        expanded += 1
        if u == goal:
            return g[u], expanded, pops
        r, c = u // width, u % width
        for dr in range(-1, 2):
            for dc in range(-1, 2):
                nr, nc = r + dr, c + dc
                if (dr == 0 and dc == 0) or nr < 0 or nc < 0 or nr >= height or nc >= width:
                    continue
                v = nr * width + nc
                new = g[u] + np.float64(cost[v])
                if new < g[v]:
                    g[v] = new
                    b = int(new / delta) % ring
                    if bsize[b] == cap:
                        wider = np.empty((ring, 2 * cap), dtype=np.int32)
                        wider[:, :cap] = bnode
                        bnode, cap = wider, 2 * cap
                    bnode[b, bsize[b]] = v
                    bsize[b] += 1
                    total += 1
    return np.inf, expanded, pops


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--size", type=int, default=1024)
    parser.add_argument("--repeat", type=int, default=7)
    args = parser.parse_args()
    cost = np.random.default_rng(0).uniform(1.0, 10.0, size=(args.size, args.size)).astype(np.float32).reshape(-1)
    goal = cost.size - 1
    runs = {"heap8": lambda: dijkstra_heap(cost, args.size, 0, goal),
            "radix": lambda: dijkstra_radix(cost, args.size, 0, goal),
            "buckets": lambda: dijkstra_buckets(cost, args.size, 0, goal, float(cost.min()), float(cost.max()))}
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
    print(json.dumps({
        "size": args.size, "cpu_seconds": seconds, "radix_over_heap8": seconds["radix"] / seconds["heap8"],
        "buckets_over_heap8": seconds["buckets"] / seconds["heap8"],
        "cost": {name: float(result[0]) for name, result in results.items()},
        "same_optimum": all(abs(results["heap8"][0] - result[0]) <= 1e-12 * results["heap8"][0]
                            for result in results.values()),
        "expanded": int(results["heap8"][1]), "pops": {name: int(result[2]) for name, result in results.items()},
        "radix_moves_per_pop": results["radix"][3] / results["radix"][2],
        "load_average": load, "load_average_end": os.getloadavg()}))


if __name__ == "__main__":
    main()
