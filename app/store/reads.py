"""Records read from the database, kept while the database is unchanged: the reads a plan
repeats (its robot, map, model alias and costmap record) cost one ``PRAGMA`` instead of a
query and a record's JSON each.

An entry is valid for one :meth:`app.db.Database.generation`, which moves with every commit of
any connection in any process (a job, a compute worker, another thread): any write drops every
entry, so a change is seen by the next read. Entries are kept per thread (the generation is
per connection, and a connection per thread) and bounded in number; a read that raises
(``NotFound``) is not kept.
"""

from __future__ import annotations

import functools
import threading
from collections.abc import Callable, Hashable
from typing import TypeVar, cast

from app.db import Database

T = TypeVar("T")
MAX_ENTRIES = 256  # per thread; past it, the thread's entries are dropped and read again


class ReadCache:
    """``get(key, read)``: ``read()``'s value, kept until the database changes."""

    def __init__(self, db: Database) -> None:
        self._db = db
        self._local = threading.local()

    def get(self, key: Hashable, read: Callable[[], T]) -> T:
        generation = self._db.generation()
        local = self._local
        if getattr(local, "generation", None) != generation or len(local.entries) >= MAX_ENTRIES:
            local.generation, local.entries = generation, {}
        entries = local.entries  # (a read that meets a newer generation inside starts a new dict: not this)
        if key in entries:
            return entries[key]
        value = entries[key] = read()
        return value


F = TypeVar("F", bound=Callable)


def cached_read(method: F) -> F:
    """A repository's read method through its store's :class:`ReadCache` (keyed by the method's
    name and its arguments' text: ``"spot@default"`` and ``ModelRef("spot", "default")`` alike)."""
    @functools.wraps(method)
    def read(self, *args):
        return self._reads.get((method.__name__, *map(str, args)), lambda: method(self, *args))

    return cast(F, read)
