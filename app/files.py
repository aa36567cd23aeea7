"""Files in the data folder: temporary files and their move into place, hashing, and checking
what an upload really is.

Everything lands under its final name by ``os.replace`` from a temporary file in the same
folder (:mod:`costmodel.io.atomic`), so a crash leaves either the old state or the new one,
never half a file.
"""

from __future__ import annotations

import hashlib
import json
import os
import shutil
import struct
import tempfile
from pathlib import Path

from costmodel.core.errors import FormatError
from costmodel.io.importers.sniff import HDF5_SIGNATURE, HEAD_BYTES, describe

CHUNK = 1 << 20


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
