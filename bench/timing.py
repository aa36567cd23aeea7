"""Timing and memory helpers of the benchmarks: wall and CPU seconds of a call, medians, the
machine's fp32 matmul rate, a process's resident memory."""

from __future__ import annotations

import time

import numpy as np


def timed(call) -> tuple[float, object]:
    started = time.perf_counter()
    result = call()
    return time.perf_counter() - started, result


def median_of(repeats: int, call) -> tuple[float, object]:
    runs = [timed(call) for _ in range(repeats)]
    return float(np.median([seconds for seconds, _ in runs])), runs[-1][1]


def median_cpu_of(repeats: int, call) -> float:
    """Median CPU seconds of this process (all threads) per call: less inflated than wall time
    when other processes compete for the cores."""
    times = []
    for _ in range(repeats):
        started = time.process_time()
        call()
        times.append(time.process_time() - started)
    return float(np.median(times))


def matmul_gflops(size: int = 2048) -> tuple[float, float]:
    """fp32 matmul rate: GFLOP per wall second, and per CPU second."""
    import torch  # here: the memory helpers below serve benches that must not load torch (bench/plan.py)

    a, b = torch.randn(size, size), torch.randn(size, size)
    a @ b
    seconds, _ = median_of(5, lambda: a @ b)
    return 2 * size**3 / seconds / 1e9, 2 * size**3 / median_cpu_of(5, lambda: a @ b) / 1e9


def memory_mb(field: str) -> float:
    """``VmHWM`` (peak resident set) or ``VmRSS`` of this process in MB, from /proc (unlike
    ``ru_maxrss``, the peak starts afresh at exec, not at the parent's size)."""
    with open("/proc/self/status") as status:
        for line in status:
            if line.startswith(field + ":"):
                return int(line.split()[1]) / 1024
    raise RuntimeError(f"{field} not in /proc/self/status")
