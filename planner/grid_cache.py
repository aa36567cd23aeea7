"""Prepared costmaps kept between plans: :class:`GridCache`.

A plan checks its costmap and, for an oriented ``[K, H, W]`` one, builds the table of every
cell's cost per move direction (:func:`planner.grid.prepare`): one O(8·H·W) pass, 34 ms of an
85 ms plan on a 16 × 512² costmap (median of 30 plans, loaded machine). A caller that plans many
times on one costmap (the service) keeps the prepared grid under a key of its own and plans on
it with :func:`planner.planning.plan_prepared`.
"""

from __future__ import annotations

import threading
from collections import OrderedDict
from collections.abc import Hashable
from typing import Callable

from planner.grid import Grid

DEFAULT_GRID_CACHE_BYTES = 128 * 2**20


class GridCache:
    """Prepared grids by key, least recently used dropped first once their cost tables and
    landmark tables (:mod:`planner.landmarks`, built as of a grid's second plan) hold more
    than ``max_bytes`` (a grid larger than that is prepared but not kept). The caller's key
    must stand for the costmap's values and layers and the options that prepare them
    (``unknown_cost``, ``lethal``, ``risk``, ``p_max``, ``failure_cost``). Thread-safe; the
    grids are only read by the searches."""

    def __init__(self, max_bytes: int = DEFAULT_GRID_CACHE_BYTES):
        self.max_bytes = int(max_bytes)
        self._grids: OrderedDict[Hashable, Grid] = OrderedDict()
        self._bytes: dict[Hashable, int] = {}  # each kept grid's bytes when last counted
        self._lock = threading.Lock()

    def __len__(self) -> int:
        return len(self._grids)

    def get(self, key: Hashable, make: Callable[[], Grid]) -> Grid:
        """The grid under ``key``, else ``make()``'s (kept while it fits). A hit on a grid whose
        landmarks have been built since it was counted counts it again (and drops what no
        longer fits)."""
        with self._lock:
            grid = self._grids.get(key)
            if grid is not None:
                self._grids.move_to_end(key)
                held = _kept_bytes(grid)
                if held != self._bytes[key]:
                    self._bytes[key] = held
                    self._trim()
                return grid
        grid = make()
        with self._lock:
            self._grids[key] = grid
            self._bytes[key] = _kept_bytes(grid)
            self._trim()
        return grid

    def _trim(self) -> None:
        """Drop the least recently used grids while the kept ones hold more than ``max_bytes``."""
        total = sum(self._bytes.values())
        while self._grids and total > self.max_bytes:
            dropped, _ = self._grids.popitem(last=False)
            total -= self._bytes.pop(dropped)


def _kept_bytes(grid: Grid) -> int:
    """What a kept grid holds: its cost table and its landmark tables."""
    return grid.cost.nbytes + grid.landmarks.nbytes
