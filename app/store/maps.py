"""Maps: Terrex map files under ``maps/``, deduplicated by content."""

from __future__ import annotations

import hashlib
import json
from collections.abc import Callable
from dataclasses import asdict, dataclass
from pathlib import Path

import numpy as np

from app.files import check_free_space, check_hdf5, disk_writes, move_into_place
from app.store.base import NotFound, Repository, described, now, sharded
from app.store.reads import cached_read
from costmodel import TerrainMap, read_map, write_map
from costmodel.core.errors import FormatError
from costmodel.io.atomic import temp_file


@dataclass(frozen=True)
class MapRecord:
    """A stored map's description (``GET /v1/maps/{id}``): ``shape`` [rows, cols], cell size
    ``resolution`` (m), ``origin`` [x, y] (m) of the grid's corner in ``frame``, ``size_m``
    [width, height], the layers' names (``channels``) and per-layer ``layers`` statistics
    (min, max, unknown_fraction), the ``source`` it was read from and its ``created`` stamp."""

    id: str
    shape: list[int] = described("[H, W] cells")
    resolution: float
    origin: list[float]
    frame: str
    size_m: list[float] = described("[width, height] in metres")
    channels: list[str]
    layers: dict[str, dict]
    source: str
    created: str

    def to_dict(self) -> dict:
        """The record as JSON (the service's MapOut)."""
        return asdict(self)


def _record(row) -> MapRecord:
    return MapRecord(**json.loads(row["info"]), source=row["source"], created=row["created"])


DIGEST_ROWS = 256  # rows of a layer hashed at a time: a map is never copied whole


def map_digest(terrain: TerrainMap) -> str:
    """sha256 of a map's content: geometry, layer names and little-endian float32 values
    (NaN canonicalised), independent of how the map was encoded."""
    digest = hashlib.sha256()
    digest.update(json.dumps({"resolution": terrain.resolution, "origin": [terrain.origin_x, terrain.origin_y],
                              "frame": terrain.frame, "shape": list(terrain.shape),
                              "layers": terrain.channels}).encode())
    for name in terrain.channels:
        layer = terrain.layers[name]
        for start in range(0, layer.shape[0], DIGEST_ROWS):
            values = np.ascontiguousarray(layer[start:start + DIGEST_ROWS], dtype="<f4")
            unknown = np.isnan(values)
            digest.update((np.where(unknown, np.float32(np.nan), values) if unknown.any() else values).data)
    return digest.hexdigest()


def _layer_stats(values: np.ndarray) -> dict:
    known = values.size - int(np.count_nonzero(np.isnan(values)))  # (a map holds no infinite value)
    return {"min": float(np.fmin.reduce(values, axis=None)) if known else None,
            "max": float(np.fmax.reduce(values, axis=None)) if known else None,
            "unknown_fraction": float(1.0 - known / values.size)}


def map_info(map_id: str, terrain: TerrainMap) -> dict:
    """The JSON description of a stored map."""
    width, height = terrain.size_m
    return {"id": map_id, "shape": list(terrain.shape), "resolution": terrain.resolution,
            "origin": [terrain.origin_x, terrain.origin_y], "frame": terrain.frame,
            "size_m": [width, height], "channels": terrain.channels,
            "layers": {name: _layer_stats(values) for name, values in terrain.layers.items()}}


@dataclass(frozen=True)
class PreparedMap:
    """A map written as a map file under a temporary name (``path``), with its ``map_id``, the
    JSON of its description (``info``) and its ``source``: what :meth:`MapRepository.publish_map`
    moves into the store. A parse worker prepares it; only a small value crosses to the service."""

    path: Path
    map_id: str
    info: str
    source: str


def prepare_map(terrain: TerrainMap, source: str, folder: Path) -> PreparedMap:
    """Check ``terrain``'s description (finite JSON) and write it as a map file under a fresh
    name in ``folder``, after checking the disk has room for its values; a refused map leaves
    nothing behind."""
    map_id = map_digest(terrain)
    info = map_info(map_id, terrain)
    try:
        encoded = json.dumps(info, allow_nan=False)
    except ValueError:
        raise FormatError(f"the map's geometry is out of range: {terrain.shape[0]} x {terrain.shape[1]} cells "
                          f"of {terrain.resolution:g} m span {info['size_m'][0]:g} x {info['size_m'][1]:g} m "
                          f"from origin ({terrain.origin_x:g}, {terrain.origin_y:g})") from None
    check_free_space(folder, sum(layer.nbytes for layer in terrain.layers.values()), f"map {map_id}")
    tmp = temp_file(folder, suffix=".h5")
    try:
        with disk_writes(f"map {map_id}"):
            write_map(tmp, terrain)
    except (ValueError, TypeError) as exc:  # h5py refuses what it cannot store
        tmp.unlink(missing_ok=True)
        raise FormatError(f"the map cannot be stored: {exc}") from None
    except BaseException:
        tmp.unlink(missing_ok=True)
        raise
    return PreparedMap(tmp, map_id, encoded, source)


class MapRepository(Repository):
    """The ``maps`` table and ``maps/``."""

    remove_costmap_files: Callable[[str], None]  # the costmaps' (CostmapRepository): a deleted map's costmaps

    def map_path(self, map_id: str) -> Path:
        return sharded(self.root / "maps", map_id, ".h5")

    def add_map(self, terrain: TerrainMap, source: str) -> tuple[MapRecord, bool]:
        """Store a map (deduplicated by content); returns (record, created). The map is checked
        before anything is written: its description must be finite JSON and the map file
        writable (a refused map leaves nothing behind)."""
        map_id = map_digest(terrain)
        if self._has_map(map_id):
            return self.get_map(map_id), False
        return self.publish_map(prepare_map(terrain, source, self.tmp))

    def publish_map(self, prepared: PreparedMap) -> tuple[MapRecord, bool]:
        """Move a prepared map file into the store and commit its row (the file is taken:
        moved, or removed when the store already holds that map); returns (record, created)."""
        with self._publishing(prepared.map_id):
            if self._has_map(prepared.map_id):
                prepared.path.unlink(missing_ok=True)
                return self.get_map(prepared.map_id), False
            try:
                path = move_into_place(prepared.path, self.map_path(prepared.map_id))
            finally:
                prepared.path.unlink(missing_ok=True)
            with self._published([path], lambda: self._has_map(prepared.map_id)), self.db.write() as conn:
                conn.execute("INSERT OR IGNORE INTO maps VALUES (?, ?, ?, ?)",
                             (prepared.map_id, prepared.info, prepared.source, now()))
        return self.get_map(prepared.map_id), True

    def _has_map(self, map_id: str) -> bool:
        return self.db.one("SELECT 1 FROM maps WHERE id = ?", (map_id,)) is not None

    def add_map_file(self, path: Path, source: str) -> tuple[MapRecord, bool]:
        """Store the map of an uploaded HDF5 map or run file."""
        check_hdf5(path, "an uploaded map")
        return self.add_map(read_map(path), source)

    @cached_read
    def get_map(self, map_id: str) -> MapRecord:
        row = self.db.one("SELECT info, source, created FROM maps WHERE id = ?", (map_id,))
        if row is None:
            raise NotFound(f"no map {map_id!r}")
        return _record(row)

    def list_maps(self) -> list[MapRecord]:
        """Every stored map, oldest first."""
        return [_record(r) for r in self.db.query("SELECT info, source, created FROM maps ORDER BY created, id")]

    def load_map(self, map_id: str) -> TerrainMap:
        self.get_map(map_id)
        return read_map(self.map_path(map_id))

    def delete_map(self, map_id: str) -> list[str]:
        """Delete a map and the costmaps computed from it; returns the costmaps' ids."""
        with self.db.write() as conn:
            costmaps = [r["id"] for r in conn.execute("SELECT id FROM costmaps WHERE map_id = ?", (map_id,))]
            if conn.execute("DELETE FROM maps WHERE id = ?", (map_id,)).rowcount == 0:  # costmaps cascade
                raise NotFound(f"no map {map_id!r}")
        self.map_path(map_id).unlink(missing_ok=True)
        for costmap_id in costmaps:
            self.remove_costmap_files(costmap_id)
        return costmaps
