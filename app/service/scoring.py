"""Costmaps on demand: resolve a model, score a stored map with it (``costmodel.model.costmaps.score``),
cache the result.

Costmaps are cached twice: on disk in the store (keyed by map id and ``name@version``, or
``builtin:geometric/<robot>``, and whether a resampled map's costmap was moved back onto its
grid; a version is immutable, so a cached costmap never goes stale) and in memory (recently used
arrays, bounded in bytes), so that planning on a known costmap costs no scoring and no I/O.
Their PNG renderings are cached in memory too (bounded in bytes): a costmap is drawn once.
"""

from __future__ import annotations

import fcntl
import os
import threading
import time
import zlib
from collections import OrderedDict
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from pathlib import Path
from typing import Generic, TypeVar

import numpy as np

from app.refs import BuiltinRef, ModelRef, model_name
from app.service import costmap_formats
from app.store import ON_MAP_GRID, CostmapRecord, Store, StripedLocks
from costmodel import TerrainMap
from costmodel.model.costmaps import ScoringModel   # a stored model version, or builtin:geometric
from planner.geometry import GridGeometry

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


class SharedLocks:
    """Striped locks over a data folder that exclude the other threads of this process and the
    other processes on the folder (a thread lock, then ``fcntl.flock`` on the stripe's file under
    ``folder``): a costmap asked for at once in two compute workers, or in one and a work thread,
    is computed once. A stripe is picked by a hash stable across processes."""

    def __init__(self, folder: Path, stripes: int = 64) -> None:
        self.folder = folder
        self._threads = StripedLocks(stripes)
        self._stripes = stripes
        self._files: dict[int, int] = {}  # stripe -> this process's descriptor of its file

    @contextmanager
    def __call__(self, key: object) -> Iterator[None]:
        stripe = zlib.crc32(repr(key).encode()) % self._stripes
        with self._threads(stripe):
            descriptor = self._files.get(stripe)
            if descriptor is None:
                self.folder.mkdir(exist_ok=True)
                descriptor = self._files[stripe] = os.open(self.folder / f"costmap-{stripe}.lock",
                                                           os.O_RDWR | os.O_CREAT, 0o644)
            fcntl.flock(descriptor, fcntl.LOCK_EX)
            try:
                yield
            finally:
                fcntl.flock(descriptor, fcntl.LOCK_UN)


def _png_key(info: CostmapRecord, layer: str, heading: str | int) -> str:
    return f"{_layer_key(info, layer, False)}:{heading}"


def cache_key(ref: ModelRef | BuiltinRef, resampled_back: bool) -> str:
    """A costmap's cache key (``Store.add_costmap``): the model's, and whether it was moved back
    onto its map's grid."""
    return str(ref) + (ON_MAP_GRID if resampled_back else "")


class Scorer:
    """Loads models (cached), scores maps with them, caches the costmaps."""

    def __init__(self, store: Store, *, model_cache_size: int = 8, costmap_cache_bytes: int = 512 << 20,
                 png_cache_bytes: int = 64 << 20) -> None:
        self.store = store
        self.models: LRU[str, ScoringModel] = LRU(model_cache_size)
        self.arrays: LRU[str, np.ndarray] = LRU(costmap_cache_bytes, weight=lambda a: a.nbytes)
        self.maps: LRU[str, TerrainMap] = LRU(costmap_cache_bytes,
                                              weight=lambda m: sum(v.nbytes for v in m.layers.values()))
        self.pngs: LRU[str, bytes] = LRU(png_cache_bytes, weight=len)
        # Separate stripes: a costmap computation takes a model lock inside its own, never
        # the other way round, so the two sets cannot deadlock. A costmap's lock is the data
        # folder's: compute workers and the work threads score into one store.
        self._model_locks = StripedLocks()
        self._costmap_locks = SharedLocks(store.root / "locks")
        self._png_locks = StripedLocks()

    def model(self, ref: ModelRef | BuiltinRef) -> ScoringModel:
        """The model of a resolved reference (``name@version``) or of a built-in one."""
        from costmodel.model.costmaps import resolve_model

        key = str(ref)
        model = self.models.get(key)
        if model is None:
            with self._model_locks(key):
                model = self.models.get(key)
                if model is None:
                    if isinstance(ref, BuiltinRef):
                        model = resolve_model(ref.model, ref.robot)
                    else:
                        from costmodel import load_model   # (torch: with the first trained model)

                        _, folder = self.store.model_dir(ref)
                        model = load_model(folder)
                    self.models.put(key, model)
        return model

    def resolution(self, ref: ModelRef | BuiltinRef) -> float:
        """The cell size of the maps a model scores, m, without loading it (its card; a built-in
        robot's profile)."""
        if isinstance(ref, BuiltinRef):
            from costmodel.core.robots import get_robot

            return get_robot(ref.robot).resolution
        return float(self.store.get_model_version(ref.name, ref.tag).resolution)

    def terrain(self, map_id: str) -> TerrainMap:
        terrain = self.maps.get(map_id)
        if terrain is None:
            terrain = self.store.load_map(map_id)
            self.maps.put(map_id, terrain)
        return terrain

    def array(self, info: CostmapRecord, layer: str = "mean", *, oriented: bool = False) -> np.ndarray:
        """A cached costmap's values, float32 (read-only: shared between requests): the cost,
        or with ``layer="sigma"`` an ensemble's σ; ``[H, W]`` (the least-cost heading), or with
        ``oriented`` its ``[K, H, W]`` heading bins."""
        key = _layer_key(info, layer, oriented)
        costs = self.arrays.get(key)
        if costs is None:
            costs = self.store.load_costmap(info.id, layer, oriented=oriented)
            costs.flags.writeable = False
            self.arrays.put(key, costs)
        return costs

    def costmap(self, map_id: str, ref: ModelRef | BuiltinRef, *,
                resample_back: bool = False) -> tuple[CostmapRecord, bool]:
        """(record, cached) of map ``map_id`` scored by model ``ref`` (resolved, or built-in),
        on the model's grid or, with ``resample_back``, on the map's (``Store.add_costmap``): the
        least-cost heading, and every heading bin of a model with K > 1 of them."""
        from costmodel.core.resample import same_grid
        from costmodel.model.costmaps import score

        # only a resampled-back costmap's cache key depends on the grids (a cache hit reads no card)
        back = resample_back and not same_grid(self.store.get_map(map_id).resolution, self.resolution(ref))
        key = cache_key(ref, back)
        info = self.store.find_costmap(map_id, key)
        if info is not None:
            return info, True
        with self._costmap_locks((map_id, key)):
            info = self.store.find_costmap(map_id, key)
            if info is not None:
                return info, True
            terrain = self.terrain(map_id)
            model = self.model(ref)
            start = time.perf_counter()
            scored = score(model, terrain, heading="all" if (model.headings or 1) > 1 else "min",
                           resample_back=resample_back)
            info = self.store.add_costmap(map_id, ref, scored, key=key, seconds=time.perf_counter() - start)
            cached_layers = [(scored.least["mean"], False)] + ([(scored.mean, True)] if scored.heading == "all" else [])
            for values, all_bins in cached_layers:
                values.flags.writeable = False
                self.arrays.put(_layer_key(info, "mean", all_bins), values)
            return info, False

    def png(self, info: CostmapRecord, grid: GridGeometry, layer: str = "mean",
            heading: str | int = "min") -> tuple[bytes, bool]:
        """(the PNG of costmap ``info`` (on ``grid``)'s ``layer`` at ``heading`` — ``"min"`` or a
        bin —, whether it was rendered now rather than cached)."""
        key = _png_key(info, layer, heading)
        png = self.pngs.get(key)
        if png is not None:
            return png, False
        with self._png_locks(key):
            png = self.pngs.get(key)
            if png is not None:
                return png, False
            title = f"{'σ of the ' if layer == 'sigma' else ''}costmap, {info.model}"
            if heading != "min":
                title += f", heading bin {heading} of {info.headings}"
            png = costmap_formats.png_bytes(self.selected(info, layer, heading), grid, title)
            self.pngs.put(key, png)
            return png, True

    def cached_png(self, info: CostmapRecord, layer: str, heading: str | int) -> bytes | None:
        """The PNG :meth:`png` drew of these, if this process still holds it."""
        return self.pngs.get(_png_key(info, layer, heading))

    def keep_png(self, info: CostmapRecord, layer: str, heading: str | int, png: bytes) -> None:
        """Hold a PNG drawn elsewhere (a compute worker) for :meth:`cached_png`: whichever worker
        drew it, a costmap's PNG is drawn once while it stays in this process's cache."""
        self.pngs.put(_png_key(info, layer, heading), png)

    def selected(self, info: CostmapRecord, layer: str = "mean", heading: str | int = "min") -> np.ndarray:
        """A costmap layer at a heading selection: ``"min"`` ``[H, W]``, bin ``k`` ``[H, W]``,
        ``"all"`` ``[K, H, W]`` (``[1, H, W]`` for an unoriented model)."""
        count = info.headings
        if heading == "min" or (count == 1 and heading == 0):
            return self.array(info, layer)
        if count == 1:
            return self.array(info, layer)[None]
        values = self.array(info, layer, oriented=True)
        return values if heading == "all" else values[int(heading)]

    def forget_costmaps(self, costmap_ids: list[str]) -> None:
        """Drop deleted costmaps' arrays and PNGs from memory."""
        gone = set(costmap_ids)
        self.arrays.discard(lambda key: key.split(":")[0] in gone)
        self.pngs.discard(lambda key: key.split(":")[0] in gone)

    def forget_map(self, map_id: str) -> None:
        self.maps.discard(lambda key: key == map_id)

    def forget_model(self, name: str) -> None:
        self.models.discard(lambda key: model_name(key) == name)


def _layer_key(info: CostmapRecord, layer: str, oriented: bool) -> str:
    """The in-memory cache key of a costmap's layer: its id first (:meth:`Scorer.forget_costmaps`),
    then its creation: a costmap deleted and computed again under its id (a robot's profile or a
    model version replaced) is read and drawn anew, also by a compute worker that never heard
    of the delete."""
    return f"{info.id}:{info.created}" + ("" if layer == "mean" else f":{layer}") + (":all" if oriented else "")
