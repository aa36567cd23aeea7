"""Costmaps on demand: resolve a model, score a stored map with it, cache the result.

Costmaps are cached twice: on disk in the store (keyed by map id and ``name@version``; a
version is immutable, so a cached costmap never goes stale) and in memory (recently used
arrays, bounded in bytes), so that planning on a known costmap costs no scoring and no I/O.
Their PNG renderings are cached in memory too (bounded in bytes): a costmap is drawn once.
"""

from __future__ import annotations

import threading
import time
from collections import OrderedDict
from collections.abc import Callable
from typing import Generic, TypeVar

import numpy as np

from app.refs import ModelRef
from app.service import costmap_formats
from app.store import Store, StripedLocks
from costmodel import TerrainMap

K = TypeVar("K")
V = TypeVar("V")


class LRU(Generic[K, V]):
    """A thread-safe least-recently-used cache bounded by total ``weight`` of its values."""

    def __init__(self, capacity: float, weight: Callable[[V], float] = lambda _: 1) -> None:
        self.capacity = capacity
        self.weight = weight
        self._items: OrderedDict[K, V] = OrderedDict()
        self._total = 0.0
        self._lock = threading.Lock()

    def get(self, key: K) -> V | None:
        with self._lock:
            value = self._items.get(key)
            if value is not None:
                self._items.move_to_end(key)
            return value

    def put(self, key: K, value: V) -> None:
        with self._lock:
            if key in self._items:
                self._total -= self.weight(self._items.pop(key))
            self._items[key] = value
            self._total += self.weight(value)
            while self._total > self.capacity and len(self._items) > 1:
                _, old = self._items.popitem(last=False)
                self._total -= self.weight(old)

    def discard(self, predicate: Callable[[K], bool]) -> None:
        with self._lock:
            for key in [k for k in self._items if predicate(k)]:
                self._total -= self.weight(self._items.pop(key))


class Scorer:
    """Loads models (cached), scores maps with them, caches the costmaps."""

    def __init__(self, store: Store, *, model_cache_size: int = 8, costmap_cache_bytes: int = 512 << 20,
                 png_cache_bytes: int = 64 << 20) -> None:
        self.store = store
        self.models: LRU[str, object] = LRU(model_cache_size)
        self.arrays: LRU[str, np.ndarray] = LRU(costmap_cache_bytes, weight=lambda a: a.nbytes)
        self.maps: LRU[str, TerrainMap] = LRU(costmap_cache_bytes,
                                              weight=lambda m: sum(v.nbytes for v in m.layers.values()))
        self.pngs: LRU[str, bytes] = LRU(png_cache_bytes, weight=len)
        # Separate stripes: a costmap computation takes a model lock inside its own, never
        # the other way round, so the two sets cannot deadlock.
        self._model_locks = StripedLocks()
        self._costmap_locks = StripedLocks()
        self._png_locks = StripedLocks()

    def model(self, ref: ModelRef):
        """The CostModel of a resolved reference (``name@version``)."""
        from costmodel import load_model

        key = str(ref)
        model = self.models.get(key)
        if model is None:
            with self._model_locks(key):
                model = self.models.get(key)
                if model is None:
                    _, folder = self.store.model_dir(ref)
                    model = load_model(folder)
                    self.models.put(key, model)
        return model

    def terrain(self, map_id: str) -> TerrainMap:
        terrain = self.maps.get(map_id)
        if terrain is None:
            terrain = self.store.load_map(map_id)
            self.maps.put(map_id, terrain)
        return terrain

    def array(self, costmap_id: str, layer: str = "mean") -> np.ndarray:
        """A cached costmap's values, float32 [H, W] (read-only: shared between requests):
        the cost, or with ``layer="sigma"`` an ensemble's σ."""
        key = _layer_key(costmap_id, layer)
        costs = self.arrays.get(key)
        if costs is None:
            costs = self.store.load_costmap(costmap_id, layer)
            costs.flags.writeable = False
            self.arrays.put(key, costs)
        return costs

    def costmap(self, map_id: str, ref: str) -> tuple[dict, np.ndarray, bool]:
        """(description, values, cached) of map ``map_id`` scored by model ``ref``."""
        resolved = self.store.resolve(ref)
        info = self.store.find_costmap(map_id, resolved)
        if info is not None:
            return info, self.array(info["id"]), True
        with self._costmap_locks((map_id, str(resolved))):
            info = self.store.find_costmap(map_id, resolved)
            if info is not None:
                return info, self.array(info["id"]), True
            terrain = self.terrain(map_id)
            model = self.model(resolved)
            start = time.perf_counter()
            layers = model.costmap_layers(terrain)
            costs = np.asarray(layers["mean"], dtype=np.float32)
            seconds = time.perf_counter() - start
            info = self.store.add_costmap(map_id, resolved, costs, {"robot": getattr(model, "robot", None),
                                                                     "seconds": seconds}, sigma=layers["sigma"])
            costs.flags.writeable = False
            self.arrays.put(info["id"], costs)
            return info, costs, False

    def png(self, info: dict, layer: str = "mean") -> tuple[bytes, bool]:
        """(the PNG of costmap ``info``'s ``layer``, whether it was rendered now rather than cached)."""
        key = _layer_key(info["id"], layer)
        png = self.pngs.get(key)
        if png is not None:
            return png, False
        with self._png_locks(key):
            png = self.pngs.get(key)
            if png is not None:
                return png, False
            title = f"{'σ of the ' if layer == 'sigma' else ''}costmap, {info['model']}"
            png = costmap_formats.png_bytes(self.array(info["id"], layer), info, title)
            self.pngs.put(key, png)
            return png, True

    def forget_costmaps(self, costmap_ids: list[str]) -> None:
        """Drop deleted costmaps' arrays and PNGs from memory."""
        gone = set(costmap_ids)
        self.arrays.discard(lambda key: key.split(":")[0] in gone)
        self.pngs.discard(lambda key: key.split(":")[0] in gone)

    def forget_map(self, map_id: str) -> None:
        self.maps.discard(lambda key: key == map_id)

    def forget_model(self, name: str) -> None:
        self.models.discard(lambda key: key.split("@")[0] == name)


def _layer_key(costmap_id: str, layer: str) -> str:
    """The in-memory cache key of a costmap's layer (the mean's is the costmap id)."""
    return costmap_id if layer == "mean" else f"{costmap_id}:{layer}"
