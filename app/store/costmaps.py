"""Costmaps: a cache of ``.npy`` layers under ``costmaps/``, computed from a map and a model
version (or a built-in cost)."""

from __future__ import annotations

import hashlib
import json
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np

from app.files import check_free_space, disk_writes, move_into_place
from app.refs import BuiltinRef, ModelRef
from app.store.base import NotFound, Repository, now, sharded
from app.store.reads import cached_read
from costmodel.io.npyfile import read_stored_npy

if TYPE_CHECKING:
    from costmodel.model.costmaps import ScoredCostmap

COSTMAP_LAYERS = ("mean", "sigma", "p_stuck")   # the cost, an ensemble's σ, a traversability model's P
ON_MAP_GRID = "|map-grid"            # cache-key suffix of a resampled costmap moved back to its map's grid


@dataclass(frozen=True)
class CostmapRecord:
    """A cached costmap: map ``map_id`` scored by ``model`` (``name@version`` or a built-in
    cost), ``shape`` [rows, cols], its stored ``layers`` (``mean``, and ``sigma`` for an
    ensemble), cost ``stats`` (min, max, mean, unknown_fraction), the ``robot`` and the
    ``seconds`` the scoring took, ``headings`` K, and the grid it lies on: ``resolution`` (m),
    ``origin`` [x, y] (m) and ``frame`` (None in records from before resampling: the map's),
    ``resampled_from`` (the map's resolution when resampled to the model's) and
    ``on_map_grid``."""

    id: str
    map_id: str
    model: str
    shape: list[int]
    stats: dict[str, float | None]
    created: str
    layers: list[str] = ("mean",)
    robot: str | None = None
    seconds: float | None = None
    headings: int = 1
    resolution: float | None = None
    origin: list[float] | None = None
    frame: str | None = None
    resampled_from: float | None = None
    on_map_grid: bool = True

    def to_dict(self) -> dict:
        """The record as JSON (as stored)."""
        return {**asdict(self), "layers": list(self.layers)}

    def layer_shape(self, oriented: bool = False) -> tuple[int, ...]:
        """The shape of a stored layer (:func:`layer_shape`)."""
        return layer_shape(self.shape, self.headings, oriented)


def layer_shape(shape: list[int], headings: int, oriented: bool) -> tuple[int, ...]:
    """A stored costmap layer's array shape: ``shape`` [H, W], or with ``oriented`` its heading
    bins ``[headings, H, W]`` — what reading it back checks (``read_stored_npy``)."""
    return (int(headings), *map(int, shape)) if oriented else tuple(map(int, shape))


class CostmapRepository(Repository):
    """The ``costmaps`` table and ``costmaps/``."""

    @staticmethod
    def costmap_id(map_id: str, key: str | ModelRef | BuiltinRef) -> str:
        return hashlib.sha256(f"{map_id}|{key}".encode()).hexdigest()

    def costmap_path(self, costmap_id: str, layer: str = "mean", *, oriented: bool = False) -> Path:
        """The ``.npy`` of a costmap's layer: ``mean`` (the cost), or an ensemble's ``sigma``;
        ``[H, W]`` (the least cost over the heading bins), or with ``oriented`` ``[K, H, W]``."""
        suffix = ("" if layer == "mean" else f".{layer}") + (".all" if oriented else "")
        return sharded(self.root / "costmaps", costmap_id, f"{suffix}.npy")

    def remove_costmap_files(self, costmap_id: str) -> None:
        """Every stored layer of a costmap (``<id>.npy``, ``<id>.<layer>[.all].npy``: whatever
        layers its model gave, not only :data:`COSTMAP_LAYERS`)."""
        shard = self.costmap_path(costmap_id).parent
        for path in shard.glob(f"{costmap_id}.*npy"):   # the id is hex: no glob pattern in it
            path.unlink(missing_ok=True)

    @cached_read
    def find_costmap(self, map_id: str, key: str | ModelRef | BuiltinRef) -> CostmapRecord | None:
        """The cached costmap of ``map_id`` under cache key ``key`` (:meth:`add_costmap`), or None."""
        row = self.db.one("SELECT info FROM costmaps WHERE map_id = ? AND model = ?", (map_id, str(key)))
        return CostmapRecord(**json.loads(row["info"])) if row else None

    def add_costmap(self, map_id: str, model: ModelRef | BuiltinRef, costmap: ScoredCostmap, *, key: str | None = None,
                    seconds: float | None = None) -> CostmapRecord:
        """Cache ``costmap`` (``costmodel.model.costmaps.score``'s result) for ``map_id`` under
        resolved ``model`` (cache key ``key``, default ``str(model)``): its least-cost layers
        ``[H, W]`` (``mean``, an ensemble's ``sigma``), and with ``heading="all"`` of a model with
        K > 1 heading bins every bin ``[K, H, W]``; the record takes the grid, K, what was
        resampled and the ``seconds`` the scoring took from it."""
        key = str(model) if key is None else key
        costmap_id = self.costmap_id(map_id, key)
        layers = dict(costmap.least or {})
        costs = layers["mean"]
        known = costs[np.isfinite(costs)]
        grid = costmap.grid
        info = {"id": costmap_id, "map_id": map_id, "model": model.model if isinstance(model, BuiltinRef)
                else str(model), "shape": list(costs.shape), "layers": list(layers),
                "stats": {"min": float(known.min()) if known.size else None,
                          "max": float(known.max()) if known.size else None,
                          "mean": float(known.mean()) if known.size else None,
                          "unknown_fraction": float(1.0 - known.size / costs.size)},
                "robot": costmap.robot, "seconds": seconds, "headings": costmap.headings,
                "resolution": grid.resolution, "origin": [grid.origin_x, grid.origin_y], "frame": grid.frame,
                "resampled_from": costmap.resampled_from, "on_map_grid": costmap.on_map_grid, "created": now()}
        oriented = costmap.layers if costmap.heading == "all" and costmap.headings > 1 else {}
        record = CostmapRecord(**info)  # a field it does not know is a bug of the caller
        files = [(layer, False, values) for layer, values in layers.items()]
        files += [(layer, True, values) for layer, values in oriented.items()]
        with self._publishing(costmap_id):
            paths = [self._write_costmap_layer(self.costmap_path(costmap_id, layer, oriented=all_bins), values)
                     for layer, all_bins, values in files]
            with self._published(paths, lambda: self._has_costmap(costmap_id)), self.db.write() as conn:
                if conn.execute("SELECT 1 FROM maps WHERE id = ?", (map_id,)).fetchone() is None:
                    raise NotFound(f"no map {map_id!r} (deleted while its costmap was computed)")
                if isinstance(model, ModelRef) and conn.execute(
                        "SELECT 1 FROM models WHERE name = ? AND version = ?",
                        (model.name, model.version)).fetchone() is None:
                    raise NotFound(f"no model {model} (deleted while its costmap was computed)")
                conn.execute("INSERT OR REPLACE INTO costmaps VALUES (?, ?, ?, ?, ?)",
                             (costmap_id, map_id, key, json.dumps(info), info["created"]))
        return record

    def _write_costmap_layer(self, path: Path, values: np.ndarray) -> Path:
        layer = np.ascontiguousarray(values, dtype=np.float32)
        check_free_space(self.tmp, layer.nbytes, f"costmap layer {path.name}")
        tmp = self.temp_file(".npy")
        try:
            with disk_writes(f"costmap layer {path.name}"):
                np.save(tmp, layer, allow_pickle=False)
            return move_into_place(tmp, path)
        finally:
            tmp.unlink(missing_ok=True)

    def _has_costmap(self, costmap_id: str) -> bool:
        return self.db.one("SELECT 1 FROM costmaps WHERE id = ?", (costmap_id,)) is not None

    @cached_read
    def get_costmap(self, costmap_id: str) -> CostmapRecord:
        row = self.db.one("SELECT info FROM costmaps WHERE id = ?", (costmap_id,))
        if row is None:
            raise NotFound(f"no costmap {costmap_id!r}")
        return CostmapRecord(**json.loads(row["info"]))

    def list_costmaps(self) -> list[CostmapRecord]:
        """Every cached costmap, oldest first."""
        return [CostmapRecord(**json.loads(r["info"])) for r in self.db.query("SELECT info FROM costmaps ORDER BY created, id")]

    def load_costmap(self, costmap_id: str, layer: str = "mean", *, oriented: bool = False) -> np.ndarray:
        """A costmap layer's values (``oriented``: its ``[K, H, W]`` heading bins)."""
        record = self.get_costmap(costmap_id)
        try:
            path = self.costmap_path(costmap_id, layer, oriented=oriented)
            return read_stored_npy(path, record.layer_shape(oriented))
        except FileNotFoundError:
            raise NotFound(f"no costmap {costmap_id!r}") from None

    def delete_costmap(self, costmap_id: str) -> None:
        with self.db.write() as conn:
            if conn.execute("DELETE FROM costmaps WHERE id = ?", (costmap_id,)).rowcount == 0:
                raise NotFound(f"no costmap {costmap_id!r}")
        self.remove_costmap_files(costmap_id)
