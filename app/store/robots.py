"""Robot profiles: the built-in team, seeded at start, and the ones posted; each with its
default model reference."""

from __future__ import annotations

import json

from app.refs import DEFAULT_ALIAS, parse_ref, check_name
from app.store.base import NotFound, Repository, now
from costmodel import ROBOTS
from costmodel.core.errors import TerrexError
from costmodel.core.robots import RobotProfile


class RobotRepository(Repository):
    """The ``robots`` table."""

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
