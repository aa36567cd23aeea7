"""costmodel.io.npyfile.read_npy_bytes: an answer's .npy body read with the header checked first."""

from __future__ import annotations

import io

import numpy as np
import pytest

from costmodel.core.errors import FormatError
from costmodel.io.npyfile import read_npy_bytes


def _npy(array: np.ndarray) -> bytes:
    buffer = io.BytesIO()
    np.save(buffer, array, allow_pickle=False)
    return buffer.getvalue()


def test_round_trip_of_c_and_fortran_order():
    values = np.arange(12, dtype=np.float32).reshape(3, 4)
    for array in (values, np.asfortranarray(values)):
        read = read_npy_bytes(_npy(array), lambda shape: None)
        np.testing.assert_array_equal(read, values)
        assert read.dtype == np.float32 and read.flags.writeable


def test_the_shape_is_refused_before_the_data_is_read():
    refused = []

    def check(shape):
        refused.append(shape)
        raise FormatError("too large")

    with pytest.raises(FormatError, match="too large"):
        read_npy_bytes(_npy(np.zeros((2, 5))), check)
    assert refused == [(2, 5)]


def test_a_truncated_or_pickled_body_is_a_format_error():
    with pytest.raises(FormatError, match="truncated"):
        read_npy_bytes(_npy(np.zeros((64, 64)))[:-8], lambda shape: None)
    buffer = io.BytesIO()
    np.save(buffer, np.array([{"a": 1}], dtype=object), allow_pickle=True)
    with pytest.raises(FormatError, match="not a plain numeric"):
        read_npy_bytes(buffer.getvalue(), lambda shape: None)
    with pytest.raises(FormatError):
        read_npy_bytes(b"not an npy", lambda shape: None)
