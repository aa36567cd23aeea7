"""Hostile ROS bags of issue 26, built for real (no tests here): a GridMap connection whose
message definition declares thousands of extra fields, chunks that inflate far beyond what
they declare (bz2 and lz4 in ROS 1 bags, zstd in MCAP), and odometry spanning 10⁸ s.

Each is small on disk. The bombs are built from streams of zeros compressed piece by piece,
so that building one never holds what it inflates to.
"""

from __future__ import annotations

import bz2
import struct
from pathlib import Path

import numpy as np

from costmodel.core.terrain_map import TerrainMap
from costmodel.ros import outputs as ros_outputs
from costmodel.ros.bags import types
from costmodel.ros.bags.writer import write_bag

MIB = 1 << 20


def small_map() -> TerrainMap:
    return TerrainMap({"elevation": np.arange(64, dtype=np.float32).reshape(8, 8) * 0.01}, 0.1)


def gridmap_bag(path: Path, *, compression: str | None = None) -> Path:
    """A ROS 1 bag of one GridMap (8 x 8) on /grid_map, its chunk ``compression`` bz2 or lz4."""
    from rosbags.rosbag1 import Writer

    store = types.typestore(1)
    message = types.build_message(store, types.GRIDMAP, ros_outputs.gridmap_message(
        small_map(), ros=1, stamp_ns=10**18, as_arrays=True))
    writer = Writer(path)
    if compression:
        writer.set_compression(Writer.CompressionFormat[compression.upper()])
    with writer:
        connection = writer.add_connection("/grid_map", types.GRIDMAP, typestore=store)
        writer.write(connection, 10**18, store.serialize_ros1(message, types.GRIDMAP))
    return path


def wide_definition_bag(path: Path, extra_fields: int) -> Path:
    """A ROS 1 bag whose GridMap connection's definition declares ``extra_fields`` more fields
    (``uint8 fK``) than grid_map's, and one message (issue 26: 200 000 fields, 6.2 MB)."""
    from rosbags.rosbag1 import Writer

    store = types.typestore(1)
    definition, _ = store.generate_msgdef(types.GRIDMAP)
    head, sep, rest = definition.partition("=" * 80)
    wide = head + "".join(f"uint8 f{k}\n" for k in range(extra_fields)) + sep + rest
    message = types.build_message(store, types.GRIDMAP, ros_outputs.gridmap_message(
        small_map(), ros=1, stamp_ns=10**18, as_arrays=True))
    data = bytes(store.serialize_ros1(message, types.GRIDMAP)) + bytes(extra_fields)
    with Writer(path) as writer:
        connection = writer.add_connection("/grid_map", types.GRIDMAP, msgdef=wide, md5sum="0" * 32)
        writer.write(connection, 10**18, data)
    return path


def _zeros_bz2(megabytes: int) -> bytes:
    """Concatenated bz2 streams of ``megabytes`` MiB of zeros (bz2 decompresses every stream)."""
    block = bz2.compress(bytes(64 * MIB), 9)
    whole, part = divmod(megabytes, 64)
    return block * whole + (bz2.compress(bytes(part * MIB), 9) if part else b"")


def _zeros_lz4(megabytes: int) -> bytes:
    """One lz4 frame of ``megabytes`` MiB of zeros, compressed 16 MiB at a time."""
    from lz4.frame import LZ4FrameCompressor

    compressor = LZ4FrameCompressor()
    out = [compressor.begin()]
    zeros = bytes(16 * MIB)
    out += [compressor.compress(zeros) for _ in range(megabytes // 16)]
    return b"".join(out) + compressor.flush()


def chunk_bomb_bag(path: Path, codec: str, megabytes: int, declared: int | None = None) -> Path:
    """A ROS 1 bag of one GridMap whose compressed chunk (``codec`` bz2 or lz4) inflates to its
    real content followed by ``megabytes`` MiB of zeros; its header's ``size`` stays the real
    content's (or is ``declared``, e.g. 2³² − 1)."""
    import lz4.frame

    gridmap_bag(path, compression=codec)
    data = bytearray(path.read_bytes())
    at = data.index(b"compression=" + codec.encode())  # the chunk record's header
    size_at = data.index(b"size=", at - 64) + 5
    header_end = data.index(b"compression=", at) + len("compression=") + len(codec)
    header_end = max(header_end, size_at + 4)
    (length,) = struct.unpack_from("<I", data, header_end)
    compressed = bytes(data[header_end + 4:header_end + 4 + length])
    real = bz2.decompress(compressed) if codec == "bz2" else lz4.frame.decompress(compressed)
    if codec == "bz2":
        bomb = bz2.compress(real, 9) + _zeros_bz2(megabytes)
    else:
        bomb = _lz4_concat(real, megabytes)
    if declared is not None:
        struct.pack_into("<I", data, size_at, declared)
    out = data[:header_end] + struct.pack("<I", len(bomb)) + bomb + data[header_end + 4 + length:]
    shift = len(bomb) - length
    # the index after the chunk points at byte offsets that did not move: only data after moved
    path.write_bytes(_shift_index(bytes(out), header_end + 4 + len(bomb), shift))
    return path


def _lz4_concat(real: bytes, megabytes: int) -> bytes:
    """One lz4 frame of ``real`` then ``megabytes`` MiB of zeros (lz4.frame.decompress reads one frame)."""
    from lz4.frame import LZ4FrameCompressor

    compressor = LZ4FrameCompressor()
    out = [compressor.begin(), compressor.compress(real)]
    zeros = bytes(16 * MIB)
    out += [compressor.compress(zeros) for _ in range(megabytes // 16)]
    return b"".join(out) + compressor.flush()


def _shift_index(data: bytes, after: int, shift: int) -> bytes:
    """Fix the bag header's ``index_pos`` (everything after the chunk moved by ``shift``)."""
    out = bytearray(data)
    at = out.index(b"index_pos=") + len(b"index_pos=")
    (index_pos,) = struct.unpack_from("<Q", out, at)
    if index_pos >= after - shift:
        struct.pack_into("<Q", out, at, index_pos + shift)
    return bytes(out)


def zstd_bomb_mcap(folder: Path, megabytes: int, declared: int) -> Path:
    """A ROS 2 MCAP bag of 30 odometry and command messages (3 s) and a blob of ``megabytes`` MiB of zeros in one
    zstd chunk, whose record (and the summary's chunk index) declare ``declared`` bytes; its
    checksum is cleared."""
    from rosbags.rosbag2 import CompressionFormat, CompressionMode, StoragePlugin, Writer

    store = types.typestore(2)
    writer = Writer(folder, version=Writer.VERSION_LATEST, storage_plugin=StoragePlugin.MCAP)
    writer.set_compression(CompressionMode.STORAGE, CompressionFormat.ZSTD)
    message = types.build_message(store, "std_msgs/msg/UInt8MultiArray",
                                  {"data": np.zeros(megabytes * MIB, dtype=np.uint8)})
    with writer:
        odometry = writer.add_connection("/odom", types.ODOMETRY, typestore=store)
        command = writer.add_connection("/cmd_vel", types.TWIST, typestore=store)
        for stamp, value in _odometry(np.arange(30) * 10**8 + 10**18):
            writer.write(odometry, stamp, store.serialize_cdr(types.build_message(store, types.ODOMETRY, value),
                                                              types.ODOMETRY))
            writer.write(command, stamp, store.serialize_cdr(types.build_message(store, types.TWIST, {
                "linear": {"x": 0.3}}), types.TWIST))
        connection = writer.add_connection("/blob", "std_msgs/msg/UInt8MultiArray", typestore=store)
        writer.write(connection, 10**18, store.serialize_cdr(message, "std_msgs/msg/UInt8MultiArray"))
    mcap = next(folder.glob("*.mcap"))
    data = bytearray(mcap.read_bytes())
    offset = 8
    while offset < len(data):
        op, length = data[offset], struct.unpack_from("<Q", data, offset + 1)[0]
        body = offset + 9
        if op == 0x06:  # chunk: start, end, uncompressed_size, crc, ...
            struct.pack_into("<QI", data, body + 16, declared, 0)
        elif op == 0x08:  # chunk index: ..., compression, compressed_size, uncompressed_size
            end = body + length
            struct.pack_into("<Q", data, end - 8, declared)
        offset = body + length
        if op == 0x02:  # footer
            break
    mcap.write_bytes(bytes(data))
    return folder


def _odometry(stamps: np.ndarray) -> list[tuple[int, dict]]:
    """Odometry messages at ``stamps`` (ns) along +x, 0.1 m apart, in frame ``map``."""
    return [(int(s), {"header": {"frame_id": "map", "stamp": {"sec": int(s // 10**9), "nanosec": int(s % 10**9)}},
                      "child_frame_id": "base",
                      "pose": {"pose": {"position": {"x": 0.1 * k, "y": 0.0, "z": 0.0},
                                        "orientation": {"x": 0.0, "y": 0.0, "z": 0.0, "w": 1.0}}}})
            for k, s in enumerate(stamps)]


def long_odometry_bag(path: Path, span_s: float, messages: int = 100) -> Path:
    """A ROS 1 bag of ``messages`` odometry messages evenly spread over ``span_s`` seconds, with
    a command topic and a GridMap (issue 26: 10⁸ s needed 7.38 GiB)."""
    stamps = (10**18 + np.linspace(0, span_s * 1e9, messages)).astype(np.int64)
    msgs = [("/odom", types.ODOMETRY, stamp, value) for stamp, value in _odometry(stamps)]
    msgs += [("/cmd_vel", types.TWIST, int(s), {"linear": {"x": 0.3}}) for s in stamps]
    msgs.append(("/grid_map", types.GRIDMAP, int(stamps[0]),
                 ros_outputs.gridmap_message(small_map(), ros=1, stamp_ns=int(stamps[0]), as_arrays=True)))
    return write_bag(path, msgs, ros=1)
