"""The compiled passes over a flat costmap that :mod:`planner.grid` makes: the costs check with
the cheapest entry and a sample of the costs in one call, the dearest passable entry, a sample
alone (an oriented direction table's).

The check reads every entry once as its bit pattern (int32 for float32, int64 for float64): a
float >= +0 orders like its bits as a signed integer, every entry with its sign bit set (a
negative cost, -0.0 or a NaN with the sign bit) reads as a negative integer, and a NaN with the
sign bit clear reads above +inf. So one integer minimum — which LLVM vectorises, where a float
minimum with NaN rules measured 3-6 × slower than numpy's ``fmin.reduce`` — answers whether
every entry is clear of the sign bit and, if so, is the cheapest non-NaN entry (or above +inf
when every entry is NaN)."""

from __future__ import annotations

import numpy as np
from numba import njit, types
from numba.extending import overload

from planner.search_rules import entry

# What :func:`lowest_and_sample` answers when some entry has its sign bit set or is +0.0: the
# caller reads the entries again (a cost <= 0 is an error, a NaN with its sign bit is merely unknown).
SIGNED = -np.inf


def _as_bits(flat):
    """``flat`` (float32 or float64) viewed as signed integers of its width (compiled only)."""
    raise NotImplementedError


@overload(_as_bits)
def _as_bits_compiled(flat):
    if flat.dtype == types.float32:
        return lambda flat: flat.view(np.int32)
    return lambda flat: flat.view(np.int64)


@njit(cache=True, nogil=True)
def lowest_and_sample(flat, unknown_cost, lethal, runs, run):
    """(the cheapest non-NaN entry of the C-contiguous ``flat`` as float64 — NaN when every entry
    is NaN, :data:`SIGNED` when some entry has its sign bit set or is +0.0 —, :func:`sampled`'s sample): one
    pass, then the sample's runs while the map's pages are still mapped in the TLB (taken
    alone, its 64 scattered runs cost a cold call 40-55 µs at 1024²)."""
    bits = _as_bits(flat)
    low = bits[0]
    for i in range(bits.size):
        b = bits[i]
        low = b if b < low else low
    sample = sampled(flat, unknown_cost, lethal, runs, run)
    if low <= 0:  # +0.0 is all zero bits
        return SIGNED, sample
    value = np.empty(1, dtype=bits.dtype)
    value[0] = low
    return np.float64(value.view(flat.dtype)[0]), sample


@njit(cache=True, nogil=True)
def passable_max(flat, unknown_cost, lethal):
    """The largest entry of ``flat`` after the unknown and lethal rules that is not blocked."""
    top = -np.inf
    for value in flat:
        x = entry(value, unknown_cost, lethal)
        if x < np.inf and x > top:
            top = x
    return top


@njit(cache=True, nogil=True)
def sampled(flat, unknown_cost, lethal, runs, run):
    """The passable entries (after the unknown and lethal rules) among ``runs`` evenly spaced
    runs of ``run`` consecutive entries of ``flat``, sorted."""
    step = max(flat.size // runs, 1)
    out = np.empty((flat.size + step - 1) // step * run, dtype=np.float64)
    passable = 0
    for first in range(0, flat.size, step):
        for i in range(first, min(first + run, flat.size)):
            x = entry(flat[i], unknown_cost, lethal)
            if x < np.inf:
                out[passable] = x
                passable += 1
    return np.sort(out[:passable])
