"""glibc's heap thresholds for whole-map scoring (``costmodel.model.dense``).

A CPU tile allocates and frees some 25 MB of activation maps (192² outputs: conv1, the pooled
map, conv2, dense1), in worker threads whose heaps glibc trims: with its adaptive thresholds
(the mmap threshold follows the largest freed block, here ~10 MB, and the trim threshold is
twice that) the free space after each tile is handed back to the kernel and faulted in again by
the next one. Measured on a 512² w = 8 costmap (2 threads, 12 tiles): ~7 000 minor page faults
and 24 ms of system time per costmap against 140–980 faults and 2–3 ms with both thresholds
held at 32 MB, the top of glibc's own adaptive range on 64-bit machines (its
``DEFAULT_MMAP_THRESHOLD_MAX``), so a heap keeps at most 32 MB of free memory on top.

:func:`hold_tile_buffers` sets them once per process, on glibc only, and not where the
process's environment already sets either (``MALLOC_*_THRESHOLD_``, ``GLIBC_TUNABLES``).
"""

from __future__ import annotations

import ctypes
import os
import platform

THRESHOLD_BYTES = 32 << 20
_M_TRIM_THRESHOLD, _M_MMAP_THRESHOLD = -1, -3      # glibc's malloc.h
_ENVIRONMENT = ("MALLOC_TRIM_THRESHOLD_", "MALLOC_MMAP_THRESHOLD_", "GLIBC_TUNABLES")
_held: bool | None = None


def hold_tile_buffers() -> bool:
    """Hold glibc's mmap and trim thresholds at :data:`THRESHOLD_BYTES` (first call only);
    True where they are held (by this call or an earlier one)."""
    global _held
    if _held is None:
        _held = False
        if platform.libc_ver()[0] == "glibc" and not any(name in os.environ for name in _ENVIRONMENT):
            mallopt = ctypes.CDLL(None).mallopt
            _held = bool(mallopt(_M_MMAP_THRESHOLD, THRESHOLD_BYTES)) and bool(mallopt(_M_TRIM_THRESHOLD, THRESHOLD_BYTES))
    return _held
