"""Opening ROS 1 and ROS 2 bags with rosbags (``AnyReader``), listing and choosing topics.

A bag is a ROS 1 ``.bag`` file or a ROS 2 bag folder (sqlite3 or MCAP storage, with its
``metadata.yaml``); the ``.db3``/``.mcap`` file inside such a folder names the folder too.
Every failure of rosbags on a missing, truncated or corrupt bag becomes a
:class:`~costmodel.core.errors.FormatError` that names the bag.
"""

from __future__ import annotations

import os
from collections.abc import Callable, Iterator, Sequence
from contextlib import contextmanager
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from costmodel.core.errors import FormatError, TerrexError
from costmodel.ros.bags.limits import MCAP_CHUNK, guard
from costmodel.ros.bags.types import typestore

Progress = Callable[[int], None]   # called with the number of messages just read


@dataclass(frozen=True)
class Topic:
    """One topic of a bag: name, message type (``pkg/msg/Type``) and message count."""

    name: str
    msgtype: str
    count: int


def bag_path(path: str | os.PathLike) -> Path:
    """The bag ``path`` names: a ROS 1 file or a ROS 2 folder; a clear error otherwise."""
    path = Path(path)
    if path.is_file() and path.suffix in (".db3", ".mcap") and (path.parent / "metadata.yaml").is_file():
        return path.parent
    if path.is_dir():
        if not (path / "metadata.yaml").is_file():
            raise FormatError(f"{path}: not a ROS 2 bag (the folder has no metadata.yaml)")
        return path
    if not path.exists():
        raise FormatError(f"{path}: no such bag")
    if path.suffix != ".bag":
        raise FormatError(f"{path}: not a bag (a ROS 1 .bag file or a ROS 2 bag folder is expected)")
    return path


@contextmanager
def open_bag(path: str | os.PathLike) -> Iterator[Any]:
    """An open ``AnyReader`` on the bag; message definitions from the bag, Terrex's typestores
    (:func:`costmodel.ros.bags.types.typestore`) for bags that carry none. What the bag
    declares is bounded before it is parsed or inflated (:mod:`costmodel.ros.bags.limits`)."""
    from rosbags.highlevel import AnyReader

    path = bag_path(path)
    ros = 1 if path.is_file() else 2
    try:
        reader = AnyReader([path], default_typestore=typestore(ros))
        guard(reader)
        reader.open()
    except TerrexError:
        raise
    except Exception as exc:  # noqa: BLE001 - rosbags raises many kinds of error on corrupt bytes
        raise FormatError(f"{path}: not a readable ROS {ros} bag ({type(exc).__name__}: {exc})") from None
    try:
        yield reader
    except TerrexError as exc:  # rosbags' MCAP decompressors are module-wide: they cannot name the bag
        if str(exc).startswith(MCAP_CHUNK):
            raise type(exc)(f"{path}: {exc}") from None
        raise
    finally:
        reader.close()


def topics_of(reader: Any) -> list[Topic]:
    """The topics of an open bag, by name."""
    counts: dict[tuple[str, str], int] = {}
    for connection in reader.connections:
        key = (connection.topic, connection.msgtype)
        counts[key] = counts.get(key, 0) + connection.msgcount
    return [Topic(name, msgtype, count) for (name, msgtype), count in sorted(counts.items())]


def list_topics(path: str | os.PathLike) -> list[Topic]:
    """Every topic of the bag at ``path`` with its type and message count."""
    with open_bag(path) as reader:
        return topics_of(reader)


def choose_topic(topics: Sequence[Topic], given: str | None, types: Sequence[str], option: str, *,
                 what: str) -> str | None:
    """The topic for one role (odometry, commands, ...).

    ``given`` names it (it must exist and have one of ``types``; ``"none"`` turns the role
    off); left None, the one topic of those types is taken, None when there is none, and an
    error asks for ``option`` when there are several. ``what`` describes the role.
    """
    wanted = " or ".join(types)
    if given is not None:
        if given.lower() == "none":
            return None
        found = [topic for topic in topics if topic.name == given]
        if not found:
            raise FormatError(f"{option} {given}: the bag has no topic {given} (topics: {_names(topics)})")
        if found[0].msgtype not in types:
            raise FormatError(f"{option} {given}: topic {given} holds {found[0].msgtype}, {what} needs {wanted}")
        return given
    candidates = [topic.name for topic in topics if topic.msgtype in types]
    if len(candidates) > 1:
        raise FormatError(f"the bag has several {wanted} topics ({', '.join(candidates)}): choose one with {option}")
    return candidates[0] if candidates else None


def _names(topics: Sequence[Topic]) -> str:
    return ", ".join(f"{topic.name} ({topic.msgtype})" for topic in topics) or "none"


def read_messages(reader: Any, topics: Sequence[str], handle: Callable[[str, int, Any], None], *,
                  progress: Progress | None = None, where: str = "bag") -> None:
    """Deserialise every message of ``topics`` in time order and call
    ``handle(topic, record_time_ns, message)``; ``progress(1)`` is called after each message."""
    connections = [c for c in reader.connections if c.topic in set(topics)]
    if not connections:
        return
    try:
        for connection, record_ns, raw in reader.messages(connections=connections):
            handle(connection.topic, int(record_ns), reader.deserialize(raw, connection.msgtype))
            if progress is not None:
                progress(1)
    except TerrexError:
        raise
    except Exception as exc:  # noqa: BLE001 - a truncated or corrupt message
        raise FormatError(f"{where}: unreadable message ({type(exc).__name__}: {exc})") from None


def header_stamp(message: Any, record_ns: int) -> int:
    """A message's ``header.stamp`` in ns, or the bag's record time when it has none (or 0)."""
    head = getattr(message, "header", None)
    if head is None:
        return record_ns
    stamp = head.stamp
    value = int(stamp.sec) * 1_000_000_000 + int(stamp.nanosec)
    return value if value > 0 else record_ns
