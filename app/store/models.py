"""Model versions (immutable, numbered, never reused) with their aliases under ``models/``."""

from __future__ import annotations

import hashlib
import json
import shutil
from collections.abc import Callable
from dataclasses import asdict, dataclass, replace
from pathlib import Path

from app.files import check_free_space, check_safetensors, disk_writes, move_into_place, sha256_file
from app.refs import LATEST, ModelRef, check_alias, check_name, parse_ref
from app.store.base import Conflict, NotFound, Repository, described, now
from app.store.reads import cached_read
from app.store.costmaps import ON_MAP_GRID
from costmodel.core.errors import ModelError
from costmodel.core.text import MAX_TEXT, check_text
from costmodel.io.model_files import CARD_FILE, WEIGHTS_FILE


MAX_CARD_BYTES = 1 << 20  # a model card's JSON (a card of 256 datasets is ~50 KB)


@dataclass(frozen=True)
class ModelVersionRecord:
    """One immutable model version (``GET /v1/models/{name}/versions/{tag}``): ``ref``
    ``name@version``, its ``aliases``, ``size_bytes`` of the weights, what its card says it
    scores (``robot``, ``cost_method``, ``channels``, ``window`` in cells, ``resolution`` in m)
    and the ``card`` itself (None in a model's list of versions)."""

    name: str
    version: int
    ref: str = described("name@version")
    aliases: list[str]
    created: str
    size_bytes: int
    robot: str | None
    cost_method: str | None
    channels: list[str] | None
    window: int | None
    resolution: float | None
    card: dict | None

    def to_dict(self) -> dict:
        """The record as JSON (the service's ModelVersionOut)."""
        return asdict(self)


@dataclass(frozen=True)
class ModelRecord:
    """A model name (``GET /v1/models/{name}``): its ``versions`` newest first (without
    cards), the ``latest`` version and the ``aliases`` (alias -> version)."""

    name: str
    latest: int
    versions: list[ModelVersionRecord]
    aliases: dict[str, int]

    def to_dict(self) -> dict:
        """The record as JSON (the service's ModelOut)."""
        return asdict(self)


@dataclass(frozen=True)
class AliasRecord:
    """An alias of model ``name`` (``PUT /v1/models/{name}/aliases/{alias}``) and the
    ``version`` it points at, ``ref`` ``name@version``."""

    name: str
    alias: str
    version: int
    ref: str = described("name@version")

    def to_dict(self) -> dict:
        """The record as JSON (the service's AliasOut)."""
        return asdict(self)


def check_card_text(card: dict) -> None:
    """Refuse (ModelError) a card holding a key or string longer than
    ``costmodel.core.text.MAX_TEXT`` or with control characters (cards are stored, listed and
    shown in the workbench)."""
    pending: list[tuple[object, str]] = [(card, CARD_FILE)]
    while pending:
        value, where = pending.pop()
        if isinstance(value, dict):
            for key, item in value.items():
                check_text(key, f"{where}: a key", MAX_TEXT, error=ModelError)
                pending.append((item, f"{where}.{key[:40]}"))
        elif isinstance(value, list):
            pending.extend((item, f"{where}[{index}]") for index, item in enumerate(value))
        elif isinstance(value, str):
            check_text(value, where, MAX_TEXT, error=ModelError)


class ModelRepository(Repository):
    """The ``model_names``, ``models`` and ``aliases`` tables and ``models/``."""

    remove_costmap_files: Callable[[str], None]  # the costmaps' (CostmapRepository): a deleted version's costmaps

    def add_model_version(self, name: str, source_dir: Path, *, job: str | None = None) -> ModelVersionRecord:
        """Validate MODEL_DIR ``source_dir`` (safetensors weights + card, loadable by
        ``costmodel.load_model``) and register it as the next version of ``name``.
        The stored card's ``name`` and ``version`` are set to the registry's; ``job`` records
        the job that produced it (a re-run of that job finds it instead of training again)."""
        from costmodel import load_model
        from costmodel.model.card_checks import parse_card

        check_name(name)
        weights, card_path = source_dir / WEIGHTS_FILE, source_dir / CARD_FILE
        if not weights.is_file() or not card_path.is_file():
            raise ModelError(f"a model needs {WEIGHTS_FILE} and {CARD_FILE}")
        check_safetensors(weights)
        if card_path.stat().st_size > MAX_CARD_BYTES:
            raise ModelError(f"{CARD_FILE} has {card_path.stat().st_size} bytes, more than {MAX_CARD_BYTES}")
        card = parse_card(card_path.read_bytes(), CARD_FILE)
        check_card_text(card)
        load_model(source_dir)  # raises ModelError naming what is wrong
        check_free_space(self.tmp, weights.stat().st_size + card_path.stat().st_size, f"model {name}")
        folder = self.temp_folder()
        stored: list[Path] = []  # the folder once renamed into place, before its row commits
        try:
            with disk_writes(f"model {name}"):
                shutil.copyfile(weights, folder / WEIGHTS_FILE)
            # The digest covers the card, which holds name and version (never reused): no other
            # row can refer to this folder, so when the transaction fails the folder goes.
            with self._published(stored), self.db.write() as conn:
                row = conn.execute("SELECT last_version FROM model_names WHERE name = ?", (name,)).fetchone()
                version = (row["last_version"] if row else 0) + 1
                card = {**card, "name": name, "version": version}
                with disk_writes(f"model {name}"):
                    (folder / CARD_FILE).write_text(json.dumps(card, indent=2), encoding="utf-8")
                digest = hashlib.sha256((sha256_file(folder / CARD_FILE) + sha256_file(folder / WEIGHTS_FILE)).encode()).hexdigest()
                stored.append(move_into_place(folder, self.root / "models" / digest))
                conn.execute("INSERT OR REPLACE INTO model_names VALUES (?, ?)", (name, version))
                conn.execute("INSERT INTO models VALUES (?, ?, ?, ?, ?, ?, ?)",
                             (name, version, digest, json.dumps(card), weights.stat().st_size, now(), job))
        finally:
            shutil.rmtree(folder, ignore_errors=True)
        return self.get_model_version(name, str(version))

    def model_made_by(self, job: str) -> ModelVersionRecord | None:
        """The model version that job ``job`` registered, or None."""
        row = self.db.one("SELECT name, version FROM models WHERE job = ?", (job,))
        return self.get_model_version(row["name"], str(row["version"])) if row else None

    @cached_read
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

    def _version_info(self, row, aliases: list[str]) -> ModelVersionRecord:
        card = json.loads(row["card"])
        # The card's fields are optional (cards are uploaded data): a card without one shows None.
        return ModelVersionRecord(
            name=row["name"], version=row["version"], ref=f"{row['name']}@{row['version']}", aliases=aliases,
            created=row["created"], size_bytes=row["size"], robot=card.get("robot"),
            cost_method=card.get("cost_method"), channels=card.get("channels"), window=card.get("window"),
            resolution=card.get("resolution"), card=card)

    @cached_read
    def get_model_version(self, name: str, tag: str) -> ModelVersionRecord:
        """One version (``tag``: number or alias) with its card."""
        resolved = self.resolve(f"{name}@{tag}")
        row = self.db.one("SELECT * FROM models WHERE name = ? AND version = ?", (resolved.name, resolved.version))
        if row is None:
            raise NotFound(f"no model {resolved}")
        return self._version_info(row, self._aliases(name).get(row["version"], []))

    def get_model(self, name: str) -> ModelRecord:
        """A model name: its versions (newest first, without cards) and aliases."""
        rows = self.db.query("SELECT * FROM models WHERE name = ? ORDER BY version DESC", (name,))
        if not rows:
            raise NotFound(f"no model {name!r}")
        aliases = self._aliases(name)
        versions = [replace(self._version_info(row, aliases.get(row["version"], [])), card=None) for row in rows]
        return ModelRecord(name, versions[0].version, versions,
                           {alias: v for v, names in aliases.items() for alias in names})

    def list_models(self) -> list[ModelRecord]:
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

    def set_alias(self, name: str, alias: str, version: int) -> AliasRecord:
        """Point ``name@alias`` at an existing ``version`` (a new alias, or a moved one)."""
        check_alias(alias, settable=True)
        self.resolve(ModelRef(name, str(version)))
        with self.db.write() as conn:
            conn.execute("INSERT OR REPLACE INTO aliases VALUES (?, ?, ?)", (name, alias, version))
        return AliasRecord(name, alias, version, f"{name}@{version}")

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
