"""The embedded store: SQLite (WAL) for metadata and jobs, files in a data folder.

Layout of the data folder (docs/api.md, "Store layout")::

    terrex.db                         SQLite: robots, maps, datasets, models, aliases,
                                      costmaps, jobs, job_events
    maps/<id[:2]>/<id>.h5             Terrex map files; id = sha256 of the map's content
    datasets/<id[:2]>/<id>.h5         run files as uploaded; id = sha256 of the file bytes
    costmaps/<id[:2]>/<id>.npy        float32 [H, W] (heading=min); id = sha256 of "map id|key",
                                      key = name@version (or builtin:geometric/<robot>), plus
                                      "|map-grid" when resampled back; <id>.sigma.npy σ;
                                      <id>.all.npy, <id>.sigma.all.npy [K, H, W] (K heading bins)
    models/<digest>/                  model.safetensors + card.json of one model version;
                                      digest = sha256 of the two files as stored
    tmp/                              uploads in flight (emptied at start)

At start the service also removes the files no row refers to (:mod:`.orphans`).

Every file is written to ``tmp/`` or beside its final name and renamed into place, and its
row is committed after the rename, so a crash never leaves a row without its file; a row
that cannot be committed (the database stays locked: :class:`app.db.StoreBusy`) takes its
file away again, so nothing is left without a row either. Model versions are immutable
integers, never reused, even after a delete.

One module per aggregate, each a repository over its tables and files that returns frozen
records (:mod:`.robots`, :mod:`.maps`, :mod:`.datasets`, :mod:`.models`, :mod:`.costmaps`;
jobs: :mod:`app.jobs`); :mod:`.schema` holds the SQL and :mod:`.base` what they share.
:class:`Store` is the one object the service, the worker, the Ray backend and the seed hold:
it opens the database and combines the repositories as mixins, whose public methods name their
aggregate (``store.get_map(id)``, ``store.add_costmap(...)``; no two repositories define one
name: ``tests/test_store.py`` checks it). Why mixins, not ``store.maps.get(id)``: the
repositories share one state (the folder, the database, the publishing locks), and where
aggregates meet they call one another through it — a robot's default model resolves against
the models, deleting a map or a model version removes the costmaps cached from it — each
repository declaring, as an annotation, the one method of another that it calls. Composed
repositories would need that wiring by hand and would rename every call site in the service,
the jobs and the tests for no change of behaviour; each aggregate's code is in its own module
either way.
"""

from __future__ import annotations

from collections.abc import Callable, Hashable
from pathlib import Path
from typing import TypeVar

from app.db import BUSY_TIMEOUT_S, Database
from app.store.base import Conflict, NotFound, StripedLocks, now
from app.store.costmaps import COSTMAP_LAYERS, ON_MAP_GRID, CostmapRecord, CostmapRepository
from app.store.datasets import DatasetRecord, DatasetRepository, dataset_info
from app.store.maps import MapRecord, MapRepository, map_digest, map_info
from app.store.models import AliasRecord, ModelRecord, ModelRepository, ModelVersionRecord
from app.store.orphans import remove_orphans
from app.store.reads import ReadCache
from app.store.robots import RobotRecord, RobotRepository
from app.store.schema import SCHEMA

__all__ = ["COSTMAP_LAYERS", "ON_MAP_GRID", "AliasRecord", "Conflict", "CostmapRecord", "DatasetRecord", "MapRecord", "ModelRecord", "ModelVersionRecord", "NotFound", "RobotRecord", "Store", "StripedLocks",
           "dataset_info", "map_digest", "map_info", "now"]

T = TypeVar("T")


class Store(RobotRepository, MapRepository, DatasetRepository, ModelRepository, CostmapRepository):
    """Metadata in SQLite, content in files under ``data_dir`` (see the module docstring)."""

    def __init__(self, data_dir: str | Path, *, busy_timeout_s: float = BUSY_TIMEOUT_S,
                 seed_robots: bool = True) -> None:
        """``seed_robots``: add the built-in robots missing from the table (a write); False for a
        process that opens the store of a running service (its compute workers), which must
        not fail to start when another writer holds the database."""
        self.root = Path(data_dir)
        self.root.mkdir(parents=True, exist_ok=True)
        self.tmp = self.root / "tmp"
        self.tmp.mkdir(exist_ok=True)
        self.db = Database(self.root / "terrex.db", SCHEMA, busy_timeout_s=busy_timeout_s)
        # Content-addressed files: two adds of one id in this process take turns, so that one
        # add's clean-up never removes the file another add's row needs.
        self._publishing = StripedLocks()
        self._reads = ReadCache(self.db)
        if seed_robots:
            self._seed_robots()

    def remove_orphans(self) -> dict[str, int]:
        """Remove store files no row refers to and temporary files (:mod:`app.store.orphans`);
        only while no other process writes the store (the service's start)."""
        self.clean_tmp()
        return remove_orphans(self.root, self.db)

    def kept(self, key: Hashable, read: Callable[[], T]) -> T:
        """``read()``'s value, kept (per thread) until the database next changes, as the store's
        own hot reads are (:class:`app.store.reads.ReadCache`): for a value made of store reads
        alone. A read that raises is not kept."""
        return self._reads.get(key, read)

    def ping(self) -> None:
        """Raise when the database cannot be read (readiness)."""
        self.db.one("SELECT 1")
