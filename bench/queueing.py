"""What closed-loop clients would wait if their plans only queued for the cores: a simulation
of bench/service.py's load (``--clients`` clients, each posting its next plan when the last is
answered) on a machine that does nothing else.

Each plan needs ``demand`` ms of CPU. At most ``threads`` plans are served at once (the work
pool's threads), sharing ``cores`` cores equally (processor sharing: each of ``n`` plans in
service runs at ``min(1, cores / n)`` of a core); the others wait in arrival order. A client's
plans take the demands in turn from its own place in the list, as the bench's clients take
their pairs. The latencies this gives are what queueing alone explains; a measured latency
above them is the rest of the machine (other processes, waits that are not for a core).
"""

from __future__ import annotations

import heapq

import numpy as np


def closed_loop_latencies(demands_ms: np.ndarray, clients: int, cores: int, threads: int,
                          plans: int) -> np.ndarray:
    """The latencies (ms) of the first ``plans`` plans answered, ``clients`` closed-loop clients
    with no time between plans, ``demands_ms`` (> 0) the CPU of each plan in turn."""
    if clients < 1 or cores < 1 or threads < 1 or len(demands_ms) == 0:
        raise ValueError("clients, cores, threads and the demands must be positive")
    demands = np.asarray(demands_ms, dtype=float)
    next_demand = list(range(clients))  # each client's next index into demands (every clients-th)
    now = 0.0
    waiting: list[tuple[float, int, int]] = []  # (arrival, client, demand index): FIFO by arrival
    serving: dict[int, tuple[float, float]] = {}  # client -> (arrival, CPU still needed)
    for client in range(clients):
        heapq.heappush(waiting, (0.0, client, next_demand[client]))
    latencies: list[float] = []
    while len(latencies) < plans:
        while waiting and len(serving) < threads:
            arrival, client, index = heapq.heappop(waiting)
            serving[client] = (arrival, demands[index % len(demands)])
        rate = min(1.0, cores / len(serving))
        client, (arrival, left) = min(serving.items(), key=lambda item: item[1][1])
        step = left / rate
        now += step
        serving = {other: (began, need - step * rate) for other, (began, need) in serving.items() if other != client}
        latencies.append(now - arrival)
        next_demand[client] += clients
        heapq.heappush(waiting, (now, client, next_demand[client]))
    return np.asarray(latencies)
