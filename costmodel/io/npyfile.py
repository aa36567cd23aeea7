""".npy and .npz files from outside: the header (version, dtype, shape) is read and checked before the data.

``np.load`` allocates whatever the header declares: a tiny file claiming shape (1e11, 3) asks
for 2.4 TB. :func:`read_npy` parses the header with numpy's own reader, lets the caller check
the shape (against the cell budget) and the file's length, and only then reads the data;
:func:`read_npz` does the same for each array of an .npz archive (compressed or not), reading
no more of a member than its checked header needs (a deflate bomb inflates no further).
"""

from __future__ import annotations

import io
import math
import os
import tokenize
import zipfile
import zlib
from collections.abc import Callable, Sequence
from functools import partial
from typing import BinaryIO

import numpy as np
from numpy.lib import format as npy_format

from costmodel.core.errors import FormatError

_HEADER_READERS = {(1, 0): npy_format.read_array_header_1_0, (2, 0): npy_format.read_array_header_2_0}


# what numpy raises for a file that is not a readable .npy (it parses the header with Python's
# tokenizer, so a corrupt header raises the tokenizer's errors)
_NOT_NPY = (ValueError, OSError, EOFError, SyntaxError, UnicodeDecodeError, tokenize.TokenError)


def read_npy(path: str | os.PathLike, check_shape: Callable[[tuple[int, ...]], None]) -> np.ndarray:
    """The array of .npy file ``path``: plain integers or floats only (no pickles, no
    objects); ``check_shape(shape)`` raises for a shape the caller refuses, before anything
    of that size is read. FormatErrors name what is wrong (without the path: callers add it)."""
    try:
        with open(path, "rb") as handle:
            return _read_checked(handle, check_shape)
    except _NOT_NPY as exc:
        raise _not_npy(exc) from None


def read_npy_bytes(data: bytes, check_shape: Callable[[tuple[int, ...]], None]) -> np.ndarray:
    """The array of the .npy held in ``data`` (an answer's body), checked as :func:`read_npy`
    checks a file: ``check_shape(shape)`` raises before anything of that size is made."""
    handle = io.BytesIO(data)
    try:
        shape, fortran_order, dtype = _checked_header(handle, check_shape, len(data))
    except _NOT_NPY as exc:
        raise _not_npy(exc) from None
    values = np.frombuffer(data, dtype=dtype, count=math.prod(shape), offset=handle.tell()).copy()
    return values.reshape(shape, order="F" if fortran_order else "C")


def read_stored_npy(path: str | os.PathLike, shape: Sequence[int]) -> np.ndarray:
    """A .npy this service wrote (a stored costmap layer), read as :func:`read_npy` reads one
    from outside and refused (FormatError) unless its shape is exactly ``shape``, what its
    record says — a file changed on disk cannot make the reader allocate more. A missing file
    raises FileNotFoundError (a costmap deleted meanwhile), as ``np.load`` did."""
    expected = tuple(int(n) for n in shape)

    def exactly(found: tuple[int, ...]) -> None:
        if tuple(found) != expected:
            raise FormatError(f"stored .npy of shape {found}, its record says {expected}")

    with open(path, "rb") as handle:
        try:
            return _read_checked(handle, exactly)
        except _NOT_NPY as exc:
            raise _not_npy(exc) from None


def _not_npy(exc: BaseException) -> FormatError:
    return FormatError(f"not a plain numeric .npy array ({type(exc).__name__}: {exc})")


def read_npz(path: str | os.PathLike, check_shape: Callable[[str, tuple[int, ...]], None]) -> dict[str, np.ndarray]:
    """The arrays of .npz file ``path`` by name, each as :func:`read_npy` reads one:
    ``check_shape(name, shape)`` raises for an array the caller refuses, before its data is
    read. FormatErrors name what is wrong (without the path: callers add it)."""
    arrays = {}
    try:
        with zipfile.ZipFile(path) as archive:
            for info in archive.infolist():
                name = info.filename.removesuffix(".npy")
                if name == info.filename:
                    raise FormatError(f"not an .npz of arrays: member {info.filename!r}")
                with archive.open(info) as member:
                    assert isinstance(member, io.BufferedIOBase)  # (zipfile's ZipExtFile)
                    shape, fortran_order, dtype = _checked_header(member, partial(check_shape, name), info.file_size)
                    data = bytearray(math.prod(shape) * dtype.itemsize)
                    if member.readinto(data) < len(data):
                        raise FormatError(f"truncated array {name!r} in the .npz")
                arrays[name] = np.frombuffer(data, dtype=dtype).reshape(shape, order="F" if fortran_order else "C")
    except (zipfile.BadZipFile, zlib.error, NotImplementedError) as exc:  # (NotImplemented: a compression zipfile lacks)
        raise FormatError(f"not a readable .npz archive ({type(exc).__name__}: {exc})") from None
    except _NOT_NPY as exc:
        raise _not_npy(exc) from None
    return arrays


def _checked_header(handle: BinaryIO | io.BufferedIOBase, check_shape: Callable[[tuple[int, ...]], None],
                    size: int) -> tuple[tuple[int, ...], bool, np.dtype]:
    """The header of the .npy at ``handle`` (``size`` bytes in all), checked: plain numbers,
    ``check_shape(shape)``, and data enough for the shape."""
    version = npy_format.read_magic(handle)
    if version not in _HEADER_READERS:
        raise FormatError(f"unsupported .npy format version {version[0]}.{version[1]}")
    shape, fortran_order, dtype = _HEADER_READERS[version](handle)
    if dtype.hasobject or dtype.kind not in "iuf" or dtype.shape:
        raise FormatError(f"not a plain numeric .npy array (dtype {dtype})")
    check_shape(shape)
    needed = math.prod(shape) * dtype.itemsize
    available = size - handle.tell()
    if available < needed:
        raise FormatError(f"truncated .npy: shape {shape} needs {needed} bytes of data, the file has {available}")
    return shape, fortran_order, dtype


def _read_checked(handle: BinaryIO, check_shape: Callable[[tuple[int, ...]], None]) -> np.ndarray:
    shape, fortran_order, dtype = _checked_header(handle, check_shape, os.fstat(handle.fileno()).st_size)
    values = np.fromfile(handle, dtype=dtype, count=math.prod(shape))
    return values.reshape(shape, order="F" if fortran_order else "C")
