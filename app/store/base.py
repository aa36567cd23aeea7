"""What every repository of the store shares: its folder, its database, the error types,
time stamps, content-addressed paths and the publish-then-commit protocol (see
:mod:`app.store`)."""

from __future__ import annotations

import shutil
import threading
import time
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from dataclasses import field
from datetime import datetime, timezone
from pathlib import Path
from typing import Any

from app.db import Database
from app.files import temp_dir
from app.store.reads import ReadCache
from costmodel.core.errors import TerrexError
from costmodel.io.atomic import temp_file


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


def described(description: str, **options: Any) -> Any:
    """A record's field with the ``description`` the service's schema of the record shows
    (``app.service.schemas.record_schema``); ``options`` as ``dataclasses.field`` takes them."""
    return field(metadata={"description": description}, **options)


def now() -> str:
    """UTC time stamp, ISO 8601 with milliseconds."""
    return datetime.now(timezone.utc).isoformat(timespec="milliseconds").replace("+00:00", "Z")


def sharded(root: Path, key: str, suffix: str) -> Path:
    return root / key[:2] / f"{key}{suffix}"


class Repository:
    """The state every repository works on: the data folder ``root``, its ``tmp/``, the
    database and the per-content publishing locks (set up by :class:`app.store.Store`)."""

    root: Path
    tmp: Path
    db: Database
    _publishing: StripedLocks
    _reads: ReadCache  # the records the hot reads (``cached_read``) keep while the database is unchanged

    def temp_file(self, suffix: str = "") -> Path:
        """A fresh file under ``tmp/`` for an upload in flight."""
        return temp_file(self.tmp, suffix=suffix)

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
