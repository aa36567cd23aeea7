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

Every file is written to ``tmp/`` or beside its final name and renamed into place, and its
row is committed after the rename, so a crash never leaves a row without its file; a row
that cannot be committed (the database stays locked: :class:`app.db.StoreBusy`) takes its
file away again, so nothing is left without a row either. Model versions are immutable
integers, never reused, even after a delete.
"""

from __future__ import annotations

import hashlib
import json
import shutil
import threading
import time
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from datetime import datetime, timezone
from pathlib import Path

import numpy as np

from app.db import BUSY_TIMEOUT_S, Database
from app.files import check_hdf5, check_safetensors, move_into_place, sha256_file, temp_dir, temp_path
from app.refs import DEFAULT_ALIAS, LATEST, BuiltinRef, ModelRef, check_alias, check_name, parse_ref
from costmodel import ROBOTS, Run, TerrainMap, read_map, read_run, write_map
from costmodel.core.robots import RobotProfile
from costmodel.core.errors import FormatError, ModelError, TerrexError
from costmodel.io.model_files import CARD_FILE, WEIGHTS_FILE

COSTMAP_LAYERS = ("mean", "sigma")   # a costmap's stored layers: the cost, and an ensemble's σ
ON_MAP_GRID = "|map-grid"            # cache-key suffix of a resampled costmap moved back to its map's grid

SCHEMA = """
CREATE TABLE IF NOT EXISTS robots (
    name TEXT PRIMARY KEY, profile TEXT NOT NULL, updated TEXT NOT NULL);
CREATE TABLE IF NOT EXISTS maps (
    id TEXT PRIMARY KEY, info TEXT NOT NULL, source TEXT NOT NULL, created TEXT NOT NULL);
CREATE TABLE IF NOT EXISTS datasets (
    id TEXT PRIMARY KEY, info TEXT NOT NULL, created TEXT NOT NULL);
CREATE TABLE IF NOT EXISTS model_names (
    name TEXT PRIMARY KEY, last_version INTEGER NOT NULL);
CREATE TABLE IF NOT EXISTS models (
    name TEXT NOT NULL, version INTEGER NOT NULL, digest TEXT NOT NULL, card TEXT NOT NULL,
    size INTEGER NOT NULL, created TEXT NOT NULL, job TEXT, PRIMARY KEY (name, version));
CREATE TABLE IF NOT EXISTS aliases (
    name TEXT NOT NULL, alias TEXT NOT NULL, version INTEGER NOT NULL,
    PRIMARY KEY (name, alias), FOREIGN KEY (name, version) REFERENCES models ON DELETE CASCADE);
CREATE TABLE IF NOT EXISTS costmaps (
    id TEXT PRIMARY KEY, map_id TEXT NOT NULL REFERENCES maps ON DELETE CASCADE,
    model TEXT NOT NULL, info TEXT NOT NULL, created TEXT NOT NULL, UNIQUE (map_id, model));
CREATE TABLE IF NOT EXISTS jobs (
    id TEXT PRIMARY KEY, kind TEXT NOT NULL, spec TEXT NOT NULL, state TEXT NOT NULL,
    progress TEXT, result TEXT, error TEXT, attempt INTEGER NOT NULL DEFAULT 0,
    cancel_requested INTEGER NOT NULL DEFAULT 0, created TEXT NOT NULL, started TEXT,
    finished TEXT);
CREATE INDEX IF NOT EXISTS jobs_state ON jobs (state, created);
CREATE TABLE IF NOT EXISTS job_events (
    seq INTEGER PRIMARY KEY AUTOINCREMENT, job_id TEXT NOT NULL REFERENCES jobs ON DELETE CASCADE,
    event TEXT NOT NULL, data TEXT NOT NULL, created TEXT NOT NULL);
CREATE INDEX IF NOT EXISTS job_events_job ON job_events (job_id, seq)
"""


class NotFound(TerrexError):
    """A resource that does not exist (the service answers 404)."""


class Conflict(TerrexError):
    """A request that contradicts the store's state (the service answers 409)."""


class StripedLocks:
    """A fixed set of locks picked by key hash: two threads working on the same key take
    turns, and the locks stay bounded however many keys a long-running service sees."""

    def __init__(self, stripes: int = 64) -> None:
        self._locks = [threading.Lock() for _ in range(stripes)]

    def __call__(self, key: object) -> threading.Lock:
        return self._locks[hash(key) % len(self._locks)]


def _remove(path: Path) -> None:
    shutil.rmtree(path, ignore_errors=True) if path.is_dir() else path.unlink(missing_ok=True)


def now() -> str:
    """UTC time stamp, ISO 8601 with milliseconds."""
    return datetime.now(timezone.utc).isoformat(timespec="milliseconds").replace("+00:00", "Z")


def map_digest(terrain: TerrainMap) -> str:
    """sha256 of a map's content: geometry, layer names and little-endian float32 values
    (NaN canonicalised), independent of how the map was encoded."""
    digest = hashlib.sha256()
    digest.update(json.dumps({"resolution": terrain.resolution, "origin": [terrain.origin_x, terrain.origin_y],
                              "frame": terrain.frame, "shape": list(terrain.shape),
                              "layers": terrain.channels}).encode())
    for name in terrain.channels:
        values = terrain.layers[name].astype("<f4")
        digest.update(np.where(np.isnan(values), np.float32(np.nan), values).tobytes())
    return digest.hexdigest()


def _layer_stats(values: np.ndarray) -> dict:
    known = values[np.isfinite(values)]
    return {"min": float(known.min()) if known.size else None,
            "max": float(known.max()) if known.size else None,
            "unknown_fraction": float(1.0 - known.size / values.size)}


def map_info(map_id: str, terrain: TerrainMap) -> dict:
    """The JSON description of a stored map."""
    width, height = terrain.size_m
    return {"id": map_id, "shape": list(terrain.shape), "resolution": terrain.resolution,
            "origin": [terrain.origin_x, terrain.origin_y], "frame": terrain.frame,
            "size_m": [width, height], "channels": terrain.channels,
            "layers": {name: _layer_stats(values) for name, values in terrain.layers.items()}}


def dataset_info(dataset_id: str, run: Run, size: int, filename: str | None) -> dict:
    """The JSON description of a stored run file."""
    return {"id": dataset_id, "robot": run.robot, "area": run.area, "source": run.source,
            "filename": filename, "size_bytes": size, "poses": len(run.trajectory),
            "duration_s": float(run.trajectory.t[-1] - run.trajectory.t[0]),
            "cost_methods": list(run.costs), "channels": run.map.channels,
            "map_shape": list(run.map.shape), "resolution": run.map.resolution}


def _sharded(root: Path, key: str, suffix: str) -> Path:
    return root / key[:2] / f"{key}{suffix}"


class Store:
    """Metadata in SQLite, content in files under ``data_dir`` (see the module docstring)."""

    def __init__(self, data_dir: str | Path, *, busy_timeout_s: float = BUSY_TIMEOUT_S) -> None:
        self.root = Path(data_dir)
        self.root.mkdir(parents=True, exist_ok=True)
        self.tmp = self.root / "tmp"
        self.tmp.mkdir(exist_ok=True)
        self.db = Database(self.root / "terrex.db", SCHEMA, busy_timeout_s=busy_timeout_s)
        # Content-addressed files: two adds of one id in this process take turns, so that one
        # add's clean-up never removes the file another add's row needs.
        self._publishing = StripedLocks()
        self._seed_robots()

    # --- files --------------------------------------------------------------------------------

    def temp_file(self, suffix: str = "") -> Path:
        """A fresh file under ``tmp/`` for an upload in flight."""
        return temp_path(self.tmp, suffix)

    def temp_folder(self) -> Path:
        """A fresh folder under ``tmp/``."""
        return temp_dir(self.tmp)

    def clean_tmp(self, older_than_s: float = 0.0) -> None:
        """Remove leftovers of uploads that a crash interrupted."""
        limit = time.time() - older_than_s
        for item in self.tmp.iterdir():
            if item.stat().st_mtime <= limit:
                _remove(item)

    @contextmanager
    def _published(self, paths: list[Path], has_row: Callable[[], bool] = lambda: False) -> Iterator[None]:
        """Around the commit of the row of files renamed into place (``paths``, which the
        block may still fill): when the commit fails the files go too, unless a row of another
        add of the same content refers to them (``has_row``)."""
        try:
            yield
        except BaseException:
            if not has_row():
                for path in paths:
                    _remove(path)
            raise

    # --- robots -------------------------------------------------------------------------------

    def _seed_robots(self) -> None:
        with self.db.write() as conn:
            for name, profile in ROBOTS.items():
                conn.execute("INSERT OR IGNORE INTO robots VALUES (?, ?, ?)",
                             (name, json.dumps({**profile.to_dict(), "default_model": f"{name}@{DEFAULT_ALIAS}"}), now()))

    def list_robots(self) -> list[dict]:
        """Every robot profile, by name."""
        return [self._robot(row) for row in self.db.query("SELECT * FROM robots ORDER BY name")]

    def get_robot(self, name: str) -> dict:
        """One robot profile, with ``default_model`` (a reference) and ``default_model_resolved``."""
        row = self.db.one("SELECT * FROM robots WHERE name = ?", (name,))
        if row is None:
            raise NotFound(f"unknown robot {name!r} (known: {', '.join(r['name'] for r in self.list_robots())})")
        return self._robot(row)

    def _robot(self, row) -> dict:
        profile = {**json.loads(row["profile"]), "builtin": row["name"] in ROBOTS}
        try:
            resolved = self.resolve(profile["default_model"])
            profile["default_model_resolved"] = str(resolved)
        except TerrexError:
            profile["default_model_resolved"] = None
        profile["updated"] = row["updated"]
        return profile

    def put_robot(self, profile: RobotProfile, default_model: str | None = None) -> tuple[dict, bool]:
        """Create or replace robot ``profile.name``'s profile (validated:
        ``costmodel.io.profiles.profile_from_dict``) with its default model (default
        ``<name>@default``); returns (profile, created)."""
        name = check_name(profile.name)
        record = {**profile.to_dict(), "default_model": str(parse_ref(default_model or f"{name}@{DEFAULT_ALIAS}"))}
        with self.db.write() as conn:
            created = conn.execute("SELECT 1 FROM robots WHERE name = ?", (name,)).fetchone() is None
            conn.execute("INSERT OR REPLACE INTO robots VALUES (?, ?, ?)", (name, json.dumps(record), now()))
        return self.get_robot(name), created

    # --- maps ---------------------------------------------------------------------------------

    def map_path(self, map_id: str) -> Path:
        return _sharded(self.root / "maps", map_id, ".h5")

    def add_map(self, terrain: TerrainMap, source: str) -> tuple[dict, bool]:
        """Store a map (deduplicated by content); returns (info, created). The map is checked
        before anything is written: its description must be finite JSON and the map file
        writable (a refused map leaves nothing behind)."""
        map_id = map_digest(terrain)
        info = map_info(map_id, terrain)
        try:
            encoded = json.dumps(info, allow_nan=False)
        except ValueError:
            raise FormatError(f"the map's geometry is out of range: {terrain.shape[0]} x {terrain.shape[1]} cells "
                              f"of {terrain.resolution:g} m span {info['size_m'][0]:g} x {info['size_m'][1]:g} m "
                              f"from origin ({terrain.origin_x:g}, {terrain.origin_y:g})") from None
        with self._publishing(map_id):
            if self._has_map(map_id):
                return self.get_map(map_id), False
            tmp = self.temp_file(".h5")
            try:
                try:
                    write_map(tmp, terrain)
                except (ValueError, TypeError) as exc:  # h5py refuses what it cannot store
                    raise FormatError(f"the map cannot be stored: {exc}") from None
                path = move_into_place(tmp, self.map_path(map_id))
            finally:
                tmp.unlink(missing_ok=True)
            with self._published([path], lambda: self._has_map(map_id)), self.db.write() as conn:
                conn.execute("INSERT OR IGNORE INTO maps VALUES (?, ?, ?, ?)", (map_id, encoded, source, now()))
        return self.get_map(map_id), True

    def _has_map(self, map_id: str) -> bool:
        return self.db.one("SELECT 1 FROM maps WHERE id = ?", (map_id,)) is not None

    def add_map_file(self, path: Path, source: str) -> tuple[dict, bool]:
        """Store the map of an uploaded HDF5 map or run file."""
        check_hdf5(path, "an uploaded map")
        return self.add_map(read_map(path), source)

    def get_map(self, map_id: str) -> dict:
        row = self.db.one("SELECT info, source, created FROM maps WHERE id = ?", (map_id,))
        if row is None:
            raise NotFound(f"no map {map_id!r}")
        return {**json.loads(row["info"]), "source": row["source"], "created": row["created"]}

    def list_maps(self) -> list[dict]:
        rows = self.db.query("SELECT info, source, created FROM maps ORDER BY created, id")
        return [{**json.loads(r["info"]), "source": r["source"], "created": r["created"]} for r in rows]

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

    # --- datasets (run files) -----------------------------------------------------------------

    def dataset_path(self, dataset_id: str) -> Path:
        return _sharded(self.root / "datasets", dataset_id, ".h5")

    def add_dataset(self, path: Path, filename: str | None = None) -> tuple[dict, bool]:
        """Validate run file ``path`` (moved into the store on success); returns (info, created)."""
        check_hdf5(path, "a dataset (run file)")
        run = read_run(path)
        dataset_id = sha256_file(path)
        info = dataset_info(dataset_id, run, path.stat().st_size, filename)
        with self._publishing(dataset_id):
            if self._has_dataset(dataset_id):
                path.unlink(missing_ok=True)
                return self.get_dataset(dataset_id), False
            stored = move_into_place(path, self.dataset_path(dataset_id))
            with self._published([stored], lambda: self._has_dataset(dataset_id)), self.db.write() as conn:
                conn.execute("INSERT OR IGNORE INTO datasets VALUES (?, ?, ?)", (dataset_id, json.dumps(info), now()))
        return self.get_dataset(dataset_id), True

    def _has_dataset(self, dataset_id: str) -> bool:
        return self.db.one("SELECT 1 FROM datasets WHERE id = ?", (dataset_id,)) is not None

    def get_dataset(self, dataset_id: str) -> dict:
        row = self.db.one("SELECT info, created FROM datasets WHERE id = ?", (dataset_id,))
        if row is None:
            raise NotFound(f"no dataset {dataset_id!r}")
        return {**json.loads(row["info"]), "created": row["created"]}

    def list_datasets(self) -> list[dict]:
        rows = self.db.query("SELECT info, created FROM datasets ORDER BY created, id")
        return [{**json.loads(r["info"]), "created": r["created"]} for r in rows]

    def load_run(self, dataset_id: str) -> Run:
        self.get_dataset(dataset_id)
        return read_run(self.dataset_path(dataset_id))

    def delete_dataset(self, dataset_id: str) -> None:
        self.get_dataset(dataset_id)
        with self.db.write() as conn:
            conn.execute("DELETE FROM datasets WHERE id = ?", (dataset_id,))
        self.dataset_path(dataset_id).unlink(missing_ok=True)

    # --- models -------------------------------------------------------------------------------

    def add_model_version(self, name: str, source_dir: Path, *, job: str | None = None) -> dict:
        """Validate MODEL_DIR ``source_dir`` (safetensors weights + card, loadable by
        ``costmodel.load_model``) and register it as the next version of ``name``.
        The stored card's ``name`` and ``version`` are set to the registry's; ``job`` records
        the job that produced it (a re-run of that job finds it instead of training again)."""
        from costmodel import load_model
        from costmodel.model.artifact import parse_card

        check_name(name)
        weights, card_path = source_dir / WEIGHTS_FILE, source_dir / CARD_FILE
        if not weights.is_file() or not card_path.is_file():
            raise ModelError(f"a model needs {WEIGHTS_FILE} and {CARD_FILE}")
        check_safetensors(weights)
        card = parse_card(card_path.read_bytes(), CARD_FILE)
        load_model(source_dir)  # raises ModelError naming what is wrong
        folder = self.temp_folder()
        stored: list[Path] = []  # the folder once renamed into place, before its row commits
        try:
            shutil.copyfile(weights, folder / WEIGHTS_FILE)
            # The digest covers the card, which holds name and version (never reused): no other
            # row can refer to this folder, so when the transaction fails the folder goes.
            with self._published(stored), self.db.write() as conn:
                row = conn.execute("SELECT last_version FROM model_names WHERE name = ?", (name,)).fetchone()
                version = (row["last_version"] if row else 0) + 1
                card = {**card, "name": name, "version": version}
                (folder / CARD_FILE).write_text(json.dumps(card, indent=2), encoding="utf-8")
                digest = hashlib.sha256((sha256_file(folder / CARD_FILE) + sha256_file(folder / WEIGHTS_FILE)).encode()).hexdigest()
                stored.append(move_into_place(folder, self.root / "models" / digest))
                conn.execute("INSERT OR REPLACE INTO model_names VALUES (?, ?)", (name, version))
                conn.execute("INSERT INTO models VALUES (?, ?, ?, ?, ?, ?, ?)",
                             (name, version, digest, json.dumps(card), weights.stat().st_size, now(), job))
        finally:
            shutil.rmtree(folder, ignore_errors=True)
        return self.get_model_version(name, str(version))

    def model_made_by(self, job: str) -> dict | None:
        """The model version that job ``job`` registered, or None."""
        row = self.db.one("SELECT name, version FROM models WHERE job = ?", (job,))
        return self.get_model_version(row["name"], str(row["version"])) if row else None

    def resolve(self, ref: str | ModelRef) -> ModelRef:
        """``name@version`` of the version a reference points at; NotFound when none."""
        ref = parse_ref(ref) if isinstance(ref, str) else ref
        if ref.version is not None:
            row = self.db.one("SELECT version FROM models WHERE name = ? AND version = ?", (ref.name, ref.version))
        elif ref.tag == LATEST:
            row = self.db.one("SELECT MAX(version) AS version FROM models WHERE name = ?", (ref.name,))
        else:
            row = self.db.one("SELECT version FROM aliases WHERE name = ? AND alias = ?", (ref.name, ref.tag))
        if row is None or row["version"] is None:  # (MAX over no rows is one row of NULL)
            raise NotFound(f"no model {ref}")
        return ModelRef(ref.name, str(row["version"]))

    def model_dir(self, ref: str | ModelRef) -> tuple[ModelRef, Path]:
        """The resolved reference and the MODEL_DIR of its version."""
        resolved = self.resolve(ref)
        row = self.db.one("SELECT digest FROM models WHERE name = ? AND version = ?", (resolved.name, resolved.version))
        if row is None:  # deleted between the two statements
            raise NotFound(f"no model {resolved}")
        return resolved, self.root / "models" / row["digest"]

    def _aliases(self, name: str) -> dict[int, list[str]]:
        by_version: dict[int, list[str]] = {}
        for row in self.db.query("SELECT alias, version FROM aliases WHERE name = ? ORDER BY alias", (name,)):
            by_version.setdefault(row["version"], []).append(row["alias"])
        return by_version

    def _version_info(self, row, aliases: list[str]) -> dict:
        card = json.loads(row["card"])
        return {"name": row["name"], "version": row["version"], "ref": f"{row['name']}@{row['version']}",
                "aliases": aliases, "created": row["created"], "size_bytes": row["size"],
                "robot": card.get("robot"), "cost_method": card.get("cost_method"),
                "channels": card.get("channels"), "window": card.get("window"),
                "resolution": card.get("resolution"), "card": card}

    def get_model_version(self, name: str, tag: str) -> dict:
        """One version (``tag``: number or alias) with its card."""
        resolved = self.resolve(f"{name}@{tag}")
        row = self.db.one("SELECT * FROM models WHERE name = ? AND version = ?", (resolved.name, resolved.version))
        if row is None:
            raise NotFound(f"no model {resolved}")
        return self._version_info(row, self._aliases(name).get(row["version"], []))

    def get_model(self, name: str) -> dict:
        """A model name: its versions (newest first, without cards) and aliases."""
        rows = self.db.query("SELECT * FROM models WHERE name = ? ORDER BY version DESC", (name,))
        if not rows:
            raise NotFound(f"no model {name!r}")
        aliases = self._aliases(name)
        versions = [self._version_info(row, aliases.get(row["version"], [])) for row in rows]
        for version in versions:
            version.pop("card")
        return {"name": name, "latest": versions[0]["version"], "versions": versions,
                "aliases": {alias: v for v, names in aliases.items() for alias in names}}

    def list_models(self) -> list[dict]:
        names = [r["name"] for r in self.db.query("SELECT DISTINCT name FROM models ORDER BY name")]
        return [self.get_model(name) for name in names]

    def robots_defaulting_to(self, name: str, *, version: int | None = None, alias: str | None = None) -> list[str]:
        """The robots whose ``default_model`` resolves to a version of model ``name`` (any,
        or ``version``), or resolves through its ``alias``: what deleting that would take away."""
        robots = []
        for row in self.db.query("SELECT name, profile FROM robots ORDER BY name"):
            ref = parse_ref(json.loads(row["profile"])["default_model"])
            if ref.name != name:
                continue
            try:
                resolved = self.resolve(ref)
            except NotFound:  # resolves to nothing now: nothing to take away
                continue
            if alias is not None:
                hit = ref.tag == alias
            else:
                hit = version is None or resolved.version == version
            if hit:
                robots.append(row["name"])
        return robots

    def _refuse_if_default(self, what: str, robots: list[str]) -> None:
        if robots:
            raise Conflict(f"{what} is the default model of robot(s) {', '.join(robots)}; point their "
                           f"default_model elsewhere first, or delete with ?force=true")

    def set_alias(self, name: str, alias: str, version: int) -> dict:
        check_alias(alias, settable=True)
        self.resolve(ModelRef(name, str(version)))
        with self.db.write() as conn:
            conn.execute("INSERT OR REPLACE INTO aliases VALUES (?, ?, ?)", (name, alias, version))
        return {"name": name, "alias": alias, "version": version, "ref": f"{name}@{version}"}

    def delete_alias(self, name: str, alias: str, *, force: bool = False) -> None:
        """Delete an alias; refused (Conflict) while a robot's default model names it, unless ``force``."""
        with self.db.write() as conn:
            if not force:
                self._refuse_if_default(f"{name}@{alias}", self.robots_defaulting_to(name, alias=alias))
            if conn.execute("DELETE FROM aliases WHERE name = ? AND alias = ?", (name, alias)).rowcount == 0:
                raise NotFound(f"no alias {name}@{alias}")

    def delete_model_version(self, name: str, version: int, *, force: bool = False) -> list[str]:
        """Delete one version (its number is never reused), its aliases and its cached
        costmaps (returns their ids); refused (Conflict) while a robot's default model
        resolves to it, unless ``force``."""
        return self._delete_models(name, version, force)

    def delete_model(self, name: str, *, force: bool = False) -> list[str]:
        """Delete every version and alias of ``name`` and their cached costmaps (returns their
        ids); refused (Conflict) while a robot's default model names it, unless ``force``."""
        return self._delete_models(name, None, force)

    def _delete_models(self, name: str, version: int | None, force: bool) -> list[str]:
        where, params = ("name = ?", (name,)) if version is None else ("name = ? AND version = ?", (name, version))
        # One transaction: the check, the rows, the costmaps they scored (no alias can move
        # and no costmap can be added in between).
        with self.db.write() as conn:
            rows = conn.execute(f"SELECT version, digest FROM models WHERE {where}", params).fetchall()
            if not rows:
                raise NotFound(f"no model {name}" + ("" if version is None else f"@{version}"))
            if not force:
                self._refuse_if_default(f"model {name}" + ("" if version is None else f"@{version}"),
                                        self.robots_defaulting_to(name, version=version))
            refs = [(f"{name}@{row['version']}{variant}",) for row in rows for variant in ("", ON_MAP_GRID)]
            costmaps = [r["id"] for ref in refs for r in conn.execute("SELECT id FROM costmaps WHERE model = ?", ref)]
            conn.execute(f"DELETE FROM models WHERE {where}", params)
            conn.executemany("DELETE FROM costmaps WHERE model = ?", refs)
        for row in rows:
            shutil.rmtree(self.root / "models" / row["digest"], ignore_errors=True)
        for costmap_id in costmaps:
            self.remove_costmap_files(costmap_id)
        return costmaps

    # --- costmaps (a cache: computed from a map and a model version) --------------------------

    @staticmethod
    def costmap_id(map_id: str, key: str | ModelRef | BuiltinRef) -> str:
        return hashlib.sha256(f"{map_id}|{key}".encode()).hexdigest()

    def costmap_path(self, costmap_id: str, layer: str = "mean", *, oriented: bool = False) -> Path:
        """The ``.npy`` of a costmap's layer: ``mean`` (the cost), or an ensemble's ``sigma``;
        ``[H, W]`` (the least cost over the heading bins), or with ``oriented`` ``[K, H, W]``."""
        suffix = ("" if layer == "mean" else f".{layer}") + (".all" if oriented else "")
        return _sharded(self.root / "costmaps", costmap_id, f"{suffix}.npy")

    def remove_costmap_files(self, costmap_id: str) -> None:
        for layer in COSTMAP_LAYERS:
            for oriented in (False, True):
                self.costmap_path(costmap_id, layer, oriented=oriented).unlink(missing_ok=True)

    def find_costmap(self, map_id: str, key: str | ModelRef | BuiltinRef) -> dict | None:
        """The cached costmap of ``map_id`` under cache key ``key`` (:meth:`add_costmap`), or None."""
        row = self.db.one("SELECT info FROM costmaps WHERE map_id = ? AND model = ?", (map_id, str(key)))
        return json.loads(row["info"]) if row else None

    def add_costmap(self, map_id: str, model: ModelRef | BuiltinRef, costs: np.ndarray, extra: dict, *,
                    key: str | None = None, sigma: np.ndarray | None = None,
                    oriented: dict[str, np.ndarray | None] | None = None) -> dict:
        """Cache ``costs`` (float32 [H, W], NaN unknown) for ``map_id`` under resolved ``model``
        (cache key ``key``, default ``str(model)``), with an ensemble's ``sigma`` of the same
        shape as a second layer and, for a model with K > 1 heading bins, ``oriented``
        ``{"mean": [K, H, W], "sigma": [K, H, W] or None}``. ``extra``: the record's other fields
        (robot, grid geometry, headings, seconds)."""
        key = str(model) if key is None else key
        costmap_id = self.costmap_id(map_id, key)
        layers = {"mean": costs} if sigma is None else {"mean": costs, "sigma": sigma}
        known = costs[np.isfinite(costs)]
        info = {"id": costmap_id, "map_id": map_id, "model": model.model if isinstance(model, BuiltinRef)
                else str(model), "shape": list(costs.shape), "layers": list(layers),
                "stats": {"min": float(known.min()) if known.size else None,
                          "max": float(known.max()) if known.size else None,
                          "mean": float(known.mean()) if known.size else None,
                          "unknown_fraction": float(1.0 - known.size / costs.size)},
                **extra, "created": now()}
        files = [(layer, False, values) for layer, values in layers.items()]
        files += [(layer, True, values) for layer, values in (oriented or {}).items() if values is not None]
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
        return info

    def _write_costmap_layer(self, path: Path, values: np.ndarray) -> Path:
        tmp = self.temp_file(".npy")
        try:
            np.save(tmp, np.ascontiguousarray(values, dtype=np.float32), allow_pickle=False)
            return move_into_place(tmp, path)
        finally:
            tmp.unlink(missing_ok=True)

    def _has_costmap(self, costmap_id: str) -> bool:
        return self.db.one("SELECT 1 FROM costmaps WHERE id = ?", (costmap_id,)) is not None

    def get_costmap(self, costmap_id: str) -> dict:
        row = self.db.one("SELECT info FROM costmaps WHERE id = ?", (costmap_id,))
        if row is None:
            raise NotFound(f"no costmap {costmap_id!r}")
        return json.loads(row["info"])

    def list_costmaps(self) -> list[dict]:
        return [json.loads(r["info"]) for r in self.db.query("SELECT info FROM costmaps ORDER BY created, id")]

    def load_costmap(self, costmap_id: str, layer: str = "mean", *, oriented: bool = False) -> np.ndarray:
        """A costmap layer's values (``oriented``: its ``[K, H, W]`` heading bins)."""
        self.get_costmap(costmap_id)
        try:
            return np.load(self.costmap_path(costmap_id, layer, oriented=oriented), allow_pickle=False)
        except FileNotFoundError:
            raise NotFound(f"no costmap {costmap_id!r}") from None

    def delete_costmap(self, costmap_id: str) -> None:
        with self.db.write() as conn:
            if conn.execute("DELETE FROM costmaps WHERE id = ?", (costmap_id,)).rowcount == 0:
                raise NotFound(f"no costmap {costmap_id!r}")
        self.remove_costmap_files(costmap_id)

    def ping(self) -> None:
        """Raise when the database cannot be read (readiness)."""
        self.db.one("SELECT 1")
