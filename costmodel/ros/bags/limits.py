"""Bounds on what a bag declares, checked before rosbags parses or inflates anything of it.

rosbags' ``AnyReader`` parses the message definition of every connection when it opens a bag
(a GridMap connection whose definition held 200 000 extra fields took 716 s of CPU and 2 GB in
its dataclass and code generation), and inflates each chunk whole, whatever the chunk says it
holds (a 10 KB bz2 chunk became 1.5 GiB). rosbags offers no hook between reading a bag's index
and parsing its definitions, so :func:`guard` wraps the ``open`` of the sub-readers of an
``AnyReader`` that is not yet open:

* ROS 2 bags whose files or messages are zstd-compressed (``compression_mode`` ``file`` or
  ``message`` in ``metadata.yaml``: they inflate without a declared size) are refused before
  anything is inflated;
* once a bag's index is read, its connections are counted and each definition is bounded in
  bytes and field lines (:data:`MAX_CONNECTIONS`, :data:`MAX_DEFINITION_BYTES`,
  :data:`MAX_DEFINITION_FIELDS`, and :data:`MAX_BAG_DEFINITION_FIELDS` over the whole bag);
* every compressed chunk (ROS 1 bz2 and lz4, MCAP lz4 and zstd) is inflated by
  :func:`costmodel.io.decompress.decompress_bounded`, bounded by the size its header declares
  (a ROS 1 chunk's ``size``, an MCAP chunk's ``uncompressed_size``), which must itself fit the
  input budget (``costmodel.core.budget.max_input_bytes``). MCAP's decompressors are rosbags'
  module-wide table, replaced (once) by bounded ones.
"""

from __future__ import annotations

from functools import partial
from pathlib import Path
from typing import Any

from costmodel.core.errors import FormatError
from costmodel.io.decompress import check_declared_bytes, decompress_bounded

MAX_CONNECTIONS = 1024               # connections (topic x type) of one bag
MAX_DEFINITION_BYTES = 1 << 18       # characters of one connection's definition (with its dependencies)
MAX_DEFINITION_FIELDS = 1024         # field lines of one connection's definition
MAX_BAG_DEFINITION_FIELDS = 16384    # field lines of all definitions of one bag together
MAX_METADATA_BYTES = 1 << 20         # a ROS 2 bag's metadata.yaml
MCAP_CHUNK = "an MCAP chunk"         # how errors of MCAP chunks begin (open_bag adds the bag's path)
# measured: rosbags parses and registers ~4000 field lines a second on this project's machine


def guard(reader: Any) -> None:
    """Make ``reader`` (a ``rosbags.highlevel.AnyReader``, not yet open) check its bags'
    declarations (module docstring) when it opens; a FormatError or BudgetError names the bag."""
    _bound_mcap_chunks()
    for sub in reader.readers:
        sub.open = partial(_open_checked, sub, sub.open)


def _open_checked(sub: Any, opened: Any) -> None:
    from rosbags.rosbag1 import Reader as Reader1

    path = Path(sub.path)
    if not isinstance(sub, Reader1):
        check_ros2_metadata(path)
    opened()
    try:
        check_definitions(sub.connections, str(path))
        if isinstance(sub, Reader1):
            _bound_rosbag1_chunks(sub, str(path))
    except BaseException:
        sub.close()
        raise


def field_lines(definition: str) -> int:
    """An upper bound of the fields (and constants) a message definition declares: its lines
    that are neither blank, comments, section separators nor ``MSG:`` headers (an IDL
    definition's lines count whole)."""
    count = 0
    for line in definition.splitlines():
        text = line.strip()
        if text and not text.startswith(("#", "//", "===", "MSG:")):
            count += 1
    return count


def check_definitions(connections: Any, where: str) -> None:
    """Refuse a bag of more than :data:`MAX_CONNECTIONS` connections, or whose message
    definitions are too long, alone or together, before any is parsed."""
    if len(connections) > MAX_CONNECTIONS:
        raise FormatError(f"{where}: {len(connections)} connections, more than the {MAX_CONNECTIONS} a bag may have")
    total = 0
    for connection in connections:
        text = connection.msgdef.data or ""
        what = f"{where}: the message definition of {connection.topic} ({connection.msgtype})"
        if len(text) > MAX_DEFINITION_BYTES:
            raise FormatError(f"{what} has {len(text)} characters, more than {MAX_DEFINITION_BYTES}")
        fields = field_lines(text)
        if fields > MAX_DEFINITION_FIELDS:
            raise FormatError(f"{what} declares {fields} fields, more than {MAX_DEFINITION_FIELDS}")
        total += fields
    if total > MAX_BAG_DEFINITION_FIELDS:
        raise FormatError(f"{where}: its message definitions declare {total} fields together, more than "
                          f"{MAX_BAG_DEFINITION_FIELDS}")


def check_ros2_metadata(folder: Path) -> None:
    """Refuse a ROS 2 bag whose ``metadata.yaml`` is over :data:`MAX_METADATA_BYTES` or whose
    files or messages are compressed as a whole (``compression_mode`` ``file``/``message``)."""
    from ruamel.yaml import YAML, YAMLError

    path = folder / "metadata.yaml"
    try:
        size = path.stat().st_size
    except OSError:
        return  # rosbags says what is missing
    if size > MAX_METADATA_BYTES:
        raise FormatError(f"{path}: {size} bytes, more than the {MAX_METADATA_BYTES} a bag's metadata may have")
    try:
        info = YAML(typ="safe").load(path.read_text(encoding="utf-8", errors="replace"))
        mode = str(info["rosbag2_bagfile_information"].get("compression_mode") or "").lower()
    except (YAMLError, KeyError, TypeError, AttributeError):
        return  # rosbags reports the malformed metadata
    if mode not in ("", "none"):
        raise FormatError(f"{folder}: a ROS 2 bag compressed as a whole (compression_mode {mode}) is not read: its "
                          f"{'files' if mode == 'file' else 'messages'} inflate without a declared size; decompress "
                          f"it first (ros2 bag decompress), or record with MCAP chunk compression")


def _bound_rosbag1_chunks(sub: Any, where: str) -> None:
    """Give each compressed chunk of an open ROS 1 reader a bounded decompressor (its header's
    ``size``, which must fit the budget)."""
    from rosbags.rosbag1.reader import Header, RecordType

    for position, chunk in list(sub.chunks.items()):
        sub.bio.seek(position)
        header = Header.read(sub.bio, RecordType.CHUNK)
        codec, size = header.get_string("compression"), header.get_uint32("size")
        if codec == "none":
            continue  # read as stored: as long as the file holds
        what = f"{where}: the {codec} chunk at byte {position}"
        check_declared_bytes(size, what)
        sub.chunks[position] = chunk._replace(
            decompressor=partial(decompress_bounded, codec=codec, declared=size, what=what))


def _mcap_chunk(codec: str, data: bytes, size: int) -> bytes:
    return decompress_bounded(data, codec, size, f"{MCAP_CHUNK} ({codec})")


def _bound_mcap_chunks() -> None:
    from rosbags.rosbag2 import storage_mcap

    for codec in ("lz4", "zstd"):
        storage_mcap.DECOMPRESSORS[codec] = partial(_mcap_chunk, codec)
