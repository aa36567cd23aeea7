"""Files in the data folder: temporary files and their move into place, hashing, and checking
what an upload really is.

Everything lands under its final name by ``os.replace`` from a temporary file in the same
folder (:mod:`costmodel.io.atomic`), so a crash leaves either the old state or the new one,
never half a file.

A full disk is no error of the service: a write that cannot complete raises
:class:`InsufficientStorage` (the service answers 507 with ``Retry-After``), and large writes
first check that they leave ``TERREX_MIN_FREE_BYTES`` free (:func:`check_free_space`), so that
the database's own small writes still find room.
"""

from __future__ import annotations

import errno
import hashlib
import json
import os
import shutil
import struct
import tempfile
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path

from costmodel.core.errors import FormatError, TerrexError
from costmodel.io.importers.sniff import HDF5_SIGNATURE, HEAD_BYTES, describe

CHUNK = 1 << 20
MIN_FREE_ENV = "TERREX_MIN_FREE_BYTES"
DEFAULT_MIN_FREE_BYTES = 64 * CHUNK
STORAGE_RETRY_AFTER_S = 30  # a disk is freed by an operator: minutes, not milliseconds
# errno of a write that found no room: disk full, quota exceeded, file size limit
DISK_FULL = (errno.ENOSPC, errno.EDQUOT, errno.EFBIG)
# how libhdf5 (through h5py) and SQLite word the same
DISK_FULL_WORDS = ("No space left", "Disk quota exceeded", "File too large", "errno = 28", "errno = 27",
                   "database or disk is full")


class InsufficientStorage(TerrexError):
    """A write that cannot complete for want of disk space (the service answers 507)."""

    retry_after_s = STORAGE_RETRY_AFTER_S


def min_free_bytes() -> int:
    """Bytes a large write must leave free on the data folder's disk (``TERREX_MIN_FREE_BYTES``)."""
    raw = os.environ.get(MIN_FREE_ENV, "").strip()
    if not raw:
        return DEFAULT_MIN_FREE_BYTES
    if not raw.isdigit():
        raise TerrexError(f"{MIN_FREE_ENV} must be a number of bytes, got {raw!r}")
    return int(raw)


def is_disk_full(exc: BaseException) -> bool:
    """Whether ``exc`` says a write found no room (errno, or libhdf5's and SQLite's words)."""
    if isinstance(exc, OSError) and exc.errno in DISK_FULL:
        return True
    return any(word in str(exc) for word in DISK_FULL_WORDS)


def check_free_space(folder: Path, needed: int, what: str) -> None:
    """Refuse (:class:`InsufficientStorage`) a write of ``needed`` bytes into ``folder`` that
    would leave less than :func:`min_free_bytes` free."""
    free = shutil.disk_usage(folder).free
    if free < needed + min_free_bytes():
        raise InsufficientStorage(f"not enough disk space for {what}: {needed} bytes to write, {free} free, "
                                  f"{min_free_bytes()} to keep ({MIN_FREE_ENV}); retry once space is freed")


@contextmanager
def disk_writes(what: str) -> Iterator[None]:
    """Writes inside the block that find a full disk raise :class:`InsufficientStorage` naming ``what``."""
    try:
        yield
    except (OSError, RuntimeError) as exc:
        if is_disk_full(exc):
            raise InsufficientStorage(f"the disk is full: {what} could not be written; retry once space is "
                                      f"freed") from None
        raise


def sha256_file(path: Path) -> str:
    """Hex sha256 of a file's bytes."""
    digest = hashlib.sha256()
    with open(path, "rb") as handle:
        for chunk in iter(lambda: handle.read(CHUNK), b""):
            digest.update(chunk)
    return digest.hexdigest()


def temp_dir(directory: Path) -> Path:
    """A fresh empty folder in ``directory``."""
    directory.mkdir(parents=True, exist_ok=True)
    return Path(tempfile.mkdtemp(prefix=".tmp-", dir=directory))


def move_into_place(tmp: Path, path: Path) -> Path:
    """Rename file or folder ``tmp`` to ``path`` (same file system); an existing folder of
    identical content (content addressing) wins and ``tmp`` is removed."""
    path.parent.mkdir(parents=True, exist_ok=True)
    if tmp.is_dir() and path.exists():
        shutil.rmtree(tmp, ignore_errors=True)
        return path
    os.replace(tmp, path)
    return path


def check_safetensors(path: Path) -> None:
    """Refuse anything but a safetensors file (8-byte little-endian header length, then a
    JSON header); pickles, zips and the rest get a message that says what they look like."""
    with open(path, "rb") as handle:
        head = handle.read(8)
        size = os.fstat(handle.fileno()).st_size
        if len(head) == 8:
            (n,) = struct.unpack("<Q", head)
            if 2 <= n <= min(size - 8, 100 * CHUNK):
                header = handle.read(n)
                try:
                    if isinstance(json.loads(header), dict):
                        return
                except (UnicodeDecodeError, ValueError):
                    pass
    kind = describe(head)
    found = f"; this looks like {kind}" if kind else ""
    raise FormatError(f"model weights must be a safetensors file{found} "
                      "(uploads are data, never code: pickles and zips are refused)")


def check_hdf5(path: Path, what: str) -> None:
    """Refuse a file that does not start with the HDF5 signature, saying what it looks like."""
    with open(path, "rb") as handle:
        head = handle.read(HEAD_BYTES)
    if not head.startswith(HDF5_SIGNATURE):
        kind = describe(head)
        found = f"; this looks like {kind}" if kind else ""
        raise FormatError(f"{what} must be an HDF5 file{found}")
