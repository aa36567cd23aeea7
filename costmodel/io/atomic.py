"""Files that appear whole or not at all: every writer in Terrex goes through here.

A file is written under a temporary name in its final folder (same file system) and moved to
its final name by ``os.replace``, so a crash leaves the old state or the new one, never half a
file under the final name; the temporary file is removed when writing fails.
"""

from __future__ import annotations

import os
import tempfile
from collections.abc import Callable
from pathlib import Path


def temp_file(directory: str | os.PathLike, *, prefix: str = ".tmp-", suffix: str = ".tmp") -> Path:
    """A fresh empty file in ``directory`` (created if missing); the caller moves or deletes it."""
    directory = Path(directory)
    directory.mkdir(parents=True, exist_ok=True)
    fd, name = tempfile.mkstemp(prefix=prefix, suffix=suffix, dir=directory)
    os.close(fd)
    return Path(name)


def write_atomically(path: str | os.PathLike, fill: Callable[[Path], None]) -> Path:
    """Create ``path`` by calling ``fill`` with a temporary path beside it (an empty file that
    ``fill`` overwrites), then renaming that over ``path``; returns ``path``."""
    path = Path(path)
    tmp = temp_file(path.parent, prefix=f".{path.name}.")
    try:
        fill(tmp)
        os.replace(tmp, path)
    except BaseException:
        tmp.unlink(missing_ok=True)
        raise
    return path
