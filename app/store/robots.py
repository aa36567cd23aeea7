"""Robot profiles: the built-in team, seeded at start, and the ones posted; each with its
default model reference."""

from __future__ import annotations

import json
from collections.abc import Callable
from dataclasses import dataclass, fields

from app.refs import DEFAULT_ALIAS, ModelRef, check_name, parse_ref
from app.store.base import NotFound, Repository, now
from app.store.reads import cached_read
from costmodel import ROBOTS
from costmodel.core.errors import TerrexError
from costmodel.core.robots import RobotProfile


@dataclass(frozen=True)
class RobotRecord:
    """A robot as stored (``GET /v1/robots/{name}``): its ``profile``, its ``default_model``
    reference, the ``name@version`` that resolves to now (``default_model_resolved``, None
    when nothing does), whether it is one of the cores' ``builtin`` robots, and when it was
    last ``updated``."""

    profile: RobotProfile
    default_model: str
    default_model_resolved: str | None
    builtin: bool
    updated: str

    @property
    def name(self) -> str:
        return self.profile.name

    def to_dict(self) -> dict:
        """The record as JSON (the service's RobotOut): the profile's fields (``window`` and
        ``window_ahead`` in cells) and the record's."""
        return {**self.profile.to_dict(), "default_model": self.default_model, "builtin": self.builtin,
                "default_model_resolved": self.default_model_resolved, "updated": self.updated}


def _profile(stored: dict) -> RobotProfile:
    """The profile of a stored row (``RobotProfile.to_dict``: lists back to tuples; the derived
    ``window``/``window_ahead`` cells and ``default_model`` are not its fields)."""
    return RobotProfile(**{field.name: tuple(stored[field.name]) if isinstance(stored[field.name], list)
                           else stored[field.name] for field in fields(RobotProfile) if field.name in stored})


class RobotRepository(Repository):
    """The ``robots`` table."""

    resolve: Callable[[str], ModelRef]  # the models' (ModelRepository.resolve): a default model's version

    def _seed_robots(self) -> None:
        with self.db.write() as conn:
            for name, profile in ROBOTS.items():
                conn.execute("INSERT OR IGNORE INTO robots VALUES (?, ?, ?)",
                             (name, json.dumps({**profile.to_dict(), "default_model": f"{name}@{DEFAULT_ALIAS}"}), now()))

    def list_robots(self) -> list[RobotRecord]:
        """Every robot profile, by name."""
        return [self._robot(row) for row in self.db.query("SELECT * FROM robots ORDER BY name")]

    @cached_read
    def get_robot(self, name: str) -> RobotRecord:
        """One robot profile, with ``default_model`` (a reference) and ``default_model_resolved``."""
        row = self.db.one("SELECT * FROM robots WHERE name = ?", (name,))
        if row is None:
            raise NotFound(f"unknown robot {name!r} (known: {', '.join(r.name for r in self.list_robots())})")
        return self._robot(row)

    def _robot(self, row) -> RobotRecord:
        stored = json.loads(row["profile"])
        try:
            resolved: str | None = str(self.resolve(stored["default_model"]))
        except TerrexError:
            resolved = None
        return RobotRecord(_profile(stored), stored["default_model"], resolved, row["name"] in ROBOTS, row["updated"])

    def put_robot(self, profile: RobotProfile, default_model: str | None = None) -> tuple[RobotRecord, bool]:
        """Create or replace robot ``profile.name``'s profile (validated:
        ``costmodel.io.profiles.profile_from_dict``) with its default model (default
        ``<name>@default``); returns (record, created)."""
        name = check_name(profile.name)
        record = {**profile.to_dict(), "default_model": str(parse_ref(default_model or f"{name}@{DEFAULT_ALIAS}"))}
        with self.db.write() as conn:
            created = conn.execute("SELECT 1 FROM robots WHERE name = ?", (name,)).fetchone() is None
            conn.execute("INSERT OR REPLACE INTO robots VALUES (?, ?, ?)", (name, json.dumps(record), now()))
        return self.get_robot(name), created
