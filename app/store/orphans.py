"""Files of the store that no row refers to, removed when the service starts.

Files are renamed into place before their row is committed (:mod:`app.store`), so a process
killed between the two (SIGKILL, a power cut) leaves a complete file that no row names; the
temporary files of writes it interrupted stay too. :func:`remove_orphans` removes both, with the
database's write lock held. It runs when the service starts, before the job runner: the data
folder's lock (``service.lock``) keeps other services away, job workers die with the service
that started them, and nothing else writes the store.
"""

from __future__ import annotations

import shutil
from pathlib import Path

from app.db import Database

# folder -> the table and column whose values name its files (costmaps: <id>.npy, <id>.sigma.npy, ...)
SHARDED = {"maps": ("maps", "id"), "datasets": ("datasets", "id"), "costmaps": ("costmaps", "id")}


def _remove(path: Path) -> None:
    shutil.rmtree(path, ignore_errors=True) if path.is_dir() else path.unlink(missing_ok=True)


def remove_orphans(root: Path, db: Database) -> dict[str, int]:
    """Remove the files under ``root``'s ``maps/``, ``datasets/``, ``costmaps/`` and ``models/``
    that no row refers to, and every temporary file there (a name starting with ``.``);
    returns how many went from each folder."""
    removed = {folder: 0 for folder in (*SHARDED, "models")}
    with db.write() as conn:
        for folder, (table, column) in SHARDED.items():
            known = {row[0] for row in conn.execute(f"SELECT {column} FROM {table}")}
            for shard in sorted((root / folder).glob("*")):
                for path in (sorted(shard.iterdir()) if shard.is_dir() else [shard]):
                    if path.name.startswith(".") or path.name.split(".")[0] not in known:
                        _remove(path)
                        removed[folder] += 1
        digests = {row[0] for row in conn.execute("SELECT digest FROM models")}
        for path in sorted((root / "models").glob("*")):
            if path.name not in digests:
                _remove(path)
                removed["models"] += 1
    return removed
