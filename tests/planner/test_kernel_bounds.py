"""The compiled kernels' own array accesses under numba's bounds checks: the relaxed atomic loads
and stores of the two-thread search (LLVM intrinsics, not numba's indexing) are checked like a
plain ``array[index]`` where numba checks bounds (``NUMBA_BOUNDSCHECK=1``, or ``boundscheck=True``
on the function), so a bounds-checked run of the planner covers them too."""

from __future__ import annotations

import numpy as np
import pytest
from numba import njit

from planner.search_rules import relaxed_load, relaxed_store


@njit(boundscheck=True)
def _checked_load(array, index):
    return relaxed_load(array, index)


@njit(boundscheck=True)
def _checked_store(array, index, value):
    relaxed_store(array, index, value)


@njit
def _unchecked_load(array, index):
    return relaxed_load(array, index)


@pytest.mark.parametrize("dtype", [np.int64, np.uint8, np.float64])
def test_relaxed_loads_and_stores_read_and_write_the_item(dtype):
    values = np.arange(6).astype(dtype)
    _checked_store(values, 4, 9)
    assert values.tolist() == [0, 1, 2, 3, 9, 5]
    assert _checked_load(values, 4) == 9 and _unchecked_load(values, 5) == 5
    strided = np.arange(12).astype(dtype)[::3]  # not contiguous: the item's address follows the stride
    assert _checked_load(strided, 2) == 6


@pytest.mark.parametrize("index", [-1, 6, 1 << 40])
def test_relaxed_loads_and_stores_out_of_bounds_raise_where_bounds_are_checked(index):
    values = np.arange(6, dtype=np.int64)
    with pytest.raises(IndexError):
        _checked_load(values, index)
    with pytest.raises(IndexError):
        _checked_store(values, index, 1)
    assert values.tolist() == list(range(6))
