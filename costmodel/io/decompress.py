"""Compressed data from outside, inflated with bounds: bz2, lz4 (frames) and zstd.

``bz2.decompress`` and its kin grow their output until the stream ends: a 10 KB bz2 chunk of a
ROS bag inflated to 1.5 GiB. :func:`decompress_bounded` inflates incrementally and stops one
byte past what the data declare they hold (a bag chunk's ``size``, an MCAP chunk's
``uncompressed_size``), and refuses a declaration over the input budget
(``costmodel.core.budget.max_input_bytes``) before inflating anything.
"""

from __future__ import annotations

import bz2
from typing import Any

from costmodel.core.budget import BudgetError, ENV_VAR, max_input_bytes
from costmodel.core.errors import FormatError

CODECS = ("bz2", "lz4", "zstd")


def _decompressor(codec: str) -> Any:
    if codec == "bz2":
        return bz2.BZ2Decompressor()
    if codec == "lz4":
        from lz4.frame import LZ4FrameDecompressor

        return LZ4FrameDecompressor()
    if codec == "zstd":
        try:
            from compression import zstd  # (Python 3.14)
        except ImportError:
            from backports import zstd  # (rosbags' dependency before 3.14)
        return zstd.ZstdDecompressor()
    raise FormatError(f"unknown compression {codec!r} (known: {', '.join(CODECS)})")


def check_declared_bytes(declared: int, what: str) -> None:
    """Refuse (BudgetError) a piece that declares more decompressed bytes than the input budget."""
    limit = max_input_bytes()
    if not 0 <= declared <= limit:
        raise BudgetError(f"{what}: declares {declared} bytes once decompressed, more than the input budget of "
                          f"{limit} bytes (4 x the cell budget as float32, {ENV_VAR} / --max-cells)")


def decompress_bounded(data: bytes, codec: str, declared: int, what: str) -> bytes:
    """``data`` (one or more concatenated ``codec`` streams) decompressed, which must give exactly
    ``declared`` bytes: refused (FormatError naming ``what``) as soon as the output passes it,
    or when the data end early; BudgetError when ``declared`` is over the input budget."""
    check_declared_bytes(declared, what)
    pieces: list[bytes] = []
    held, pending = 0, data
    while True:
        inflater = _decompressor(codec)
        try:
            piece = inflater.decompress(pending, declared + 1 - held)
        except MemoryError:
            raise
        except Exception as exc:  # noqa: BLE001 - corrupt data: each library raises its own kinds
            raise FormatError(f"{what}: corrupt {codec} data ({type(exc).__name__}: {exc})") from None
        held += len(piece)
        pieces.append(piece)
        if held > declared:
            raise FormatError(f"{what}: {codec} data inflate beyond the {declared} bytes declared (a decompression "
                              f"bomb)")
        if not inflater.eof:
            raise FormatError(f"{what}: truncated {codec} data ({held} of {declared} bytes)")
        pending = inflater.unused_data
        if not pending:
            break
    if held != declared:
        raise FormatError(f"{what}: {codec} data hold {held} bytes, {declared} declared")
    return pieces[0] if len(pieces) == 1 else b"".join(pieces)
