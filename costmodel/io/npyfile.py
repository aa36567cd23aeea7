""".npy files from outside: the header (version, dtype, shape) is read and checked before the data.

``np.load`` allocates whatever the header declares: a tiny file claiming shape (1e11, 3) asks
for 2.4 TB. :func:`read_npy` parses the header with numpy's own reader, lets the caller check
the shape (against the cell budget) and the file's length, and only then reads the data.
"""

from __future__ import annotations

import math
import os
import tokenize
from collections.abc import Callable, Sequence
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


def _read_checked(handle: BinaryIO, check_shape: Callable[[tuple[int, ...]], None]) -> np.ndarray:
    version = npy_format.read_magic(handle)
    if version not in _HEADER_READERS:
        raise FormatError(f"unsupported .npy format version {version[0]}.{version[1]}")
    shape, fortran_order, dtype = _HEADER_READERS[version](handle)
    if dtype.hasobject or dtype.kind not in "iuf" or dtype.shape:
        raise FormatError(f"not a plain numeric .npy array (dtype {dtype})")
    check_shape(shape)
    count = math.prod(shape)
    available = os.fstat(handle.fileno()).st_size - handle.tell()
    if available < count * dtype.itemsize:
        raise FormatError(f"truncated .npy: shape {shape} needs {count * dtype.itemsize} bytes of data, "
                          f"the file has {available}")
    values = np.fromfile(handle, dtype=dtype, count=count)
    return values.reshape(shape, order="F" if fortran_order else "C")
