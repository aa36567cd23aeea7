"""SQLite in WAL mode, shared by the service process and its job workers.

WAL lets readers run while one writer commits; write transactions start with
``BEGIN IMMEDIATE`` so that two processes never deadlock upgrading a read lock, and a busy
timeout makes a writer wait its turn instead of failing at once. A writer that still finds
the lock taken after the timeout gets :class:`StoreBusy` (the service answers 503 with
``Retry-After``): the service waits seconds at most, a job worker longer. A write that finds
the disk full gets :class:`app.files.InsufficientStorage` (507); the transaction is rolled back.
"""

from __future__ import annotations

import shutil
import sqlite3
import threading
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path

from app.files import InsufficientStorage, is_disk_full, min_free_bytes

BUSY_TIMEOUT_S = 30.0


class StoreBusy(Exception):
    """Another connection held the database's lock for longer than the busy timeout."""


def _busy(exc: sqlite3.OperationalError) -> bool:
    message = str(exc).lower()
    return "locked" in message or "busy" in message


class Database:
    """One SQLite file; a connection per thread (sqlite3 connections are not thread-safe)."""

    def __init__(self, path: Path, schema: str, *, busy_timeout_s: float = BUSY_TIMEOUT_S) -> None:
        self.path = Path(path)
        self.busy_timeout_s = busy_timeout_s
        self._local = threading.local()
        self._commits = 0  # write transactions this object committed (any thread)
        # CREATE ... IF NOT EXISTS statements: safe when several processes open the file at once.
        with self._busy_as_store_busy():
            self._connection().executescript(schema)

    def _connection(self) -> sqlite3.Connection:
        conn = getattr(self._local, "conn", None)
        if conn is None:
            conn = sqlite3.connect(self.path, timeout=self.busy_timeout_s, isolation_level=None,
                                   check_same_thread=False)
            conn.row_factory = sqlite3.Row
            conn.execute(f"PRAGMA busy_timeout={int(self.busy_timeout_s * 1000)}")
            conn.execute("PRAGMA journal_mode=WAL")
            conn.execute("PRAGMA synchronous=NORMAL")  # durable across process crashes in WAL mode
            conn.execute("PRAGMA foreign_keys=ON")
            self._local.conn = conn
        return conn

    @contextmanager
    def _busy_as_store_busy(self) -> Iterator[None]:
        try:
            yield
        except sqlite3.OperationalError as exc:
            if _busy(exc):
                raise StoreBusy(f"the store's database is busy (locked by another writer for more than "
                                f"{self.busy_timeout_s:g} s)") from None
            if is_disk_full(exc) or ("disk i/o error" in str(exc).lower() and self._disk_low()):
                raise InsufficientStorage("the disk is full: the store's database could not be written; retry "
                                          "once space is freed") from None
            raise

    def _disk_low(self) -> bool:
        """Whether the database's disk has less than the free space writes must leave (an I/O
        error of SQLite there is a full disk)."""
        try:
            return shutil.disk_usage(self.path.parent).free < min_free_bytes()
        except OSError:
            return False

    def query(self, sql: str, params: tuple | dict = ()) -> list[sqlite3.Row]:
        """All rows of one read statement."""
        with self._busy_as_store_busy():
            return self._connection().execute(sql, params).fetchall()

    def one(self, sql: str, params: tuple | dict = ()) -> sqlite3.Row | None:
        """The first row of one read statement, or None."""
        with self._busy_as_store_busy():
            return self._connection().execute(sql, params).fetchone()

    @contextmanager
    def write(self) -> Iterator[sqlite3.Connection]:
        """A write transaction: committed when the block ends, rolled back on an exception;
        :class:`StoreBusy` when the lock stays taken past the busy timeout."""
        conn = self._connection()
        with self._busy_as_store_busy():
            conn.execute("BEGIN IMMEDIATE")
            try:
                yield conn
                conn.execute("COMMIT")
                self._commits += 1
            except BaseException:
                if conn.in_transaction:
                    conn.execute("ROLLBACK")
                raise

    def generation(self) -> tuple[int, int]:
        """A value that changes whenever the database may have changed, as this thread sees it:
        SQLite's ``data_version`` of this thread's connection (which moves with every commit of
        another connection, in any process) and the commits made through this object (which
        include this connection's own)."""
        commits = self._commits  # (read first: a commit after it shows in the next generation)
        with self._busy_as_store_busy():
            return self._connection().execute("PRAGMA data_version").fetchone()[0], commits

    def close(self) -> None:
        """Close this thread's connection (others close when their threads end)."""
        conn = getattr(self._local, "conn", None)
        if conn is not None:
            conn.close()
            self._local.conn = None
