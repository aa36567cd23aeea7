"""Heading bins of grid moves, for oriented costmaps ``[K, H, W]``.

Convention (shared with ``costmodel``'s oriented costmaps): heading bin ``k`` of ``K`` is centred
on the heading ``2πk/K`` measured from +x (increasing columns) counter-clockwise, towards +y
(increasing rows; row 0 is the bottom of a Terrex map). A move by ``(d_row, d_col)`` has the
heading ``atan2(d_row, d_col)``; it reads the bin whose centre is nearest to that heading. When
the heading lies exactly between two bin centres (diagonal moves with ``K = 4`` or ``12``, the
moves along y with ``K = 2``) the move reads the **mean** of the two bins. With ``K`` a multiple
of 8 every move reads exactly one bin (for ``K = 16``: bins 0, 2, …, 14; the odd bins are
headings no 8-connected move has).
"""

from __future__ import annotations

import math

import numpy as np

# The 8 moves in the order the compiled search uses (planner.search offsets): 4 axial, 4 diagonal.
MOVE_ROWS = (-1, 1, 0, 0, -1, -1, 1, 1)
MOVE_COLS = (0, 0, -1, 1, -1, 1, -1, 1)
TIE_TOLERANCE = 1e-9


def heading_bins(heading: float, headings: int) -> tuple[int, int]:
    """The bin (twice) of ``heading`` (rad) among ``headings`` bins, or the two bins it lies
    exactly between."""
    position = (heading % (2.0 * math.pi)) * headings / (2.0 * math.pi)
    low = math.floor(position)
    if abs(position - low - 0.5) <= TIE_TOLERANCE:
        return low % headings, (low + 1) % headings
    nearest = round(position) % headings
    return nearest, nearest


def move_bins(headings: int) -> tuple[np.ndarray, np.ndarray]:
    """``(a, b)`` int64 ``[8]``: the bins each of the 8 moves reads (``a == b`` unless a tie)."""
    pairs = [heading_bins(math.atan2(dr, dc), headings) for dr, dc in zip(MOVE_ROWS, MOVE_COLS)]
    return np.array([p[0] for p in pairs], dtype=np.int64), np.array([p[1] for p in pairs], dtype=np.int64)


def move_index(d_row: np.ndarray, d_col: np.ndarray) -> np.ndarray:
    """Index (0..7, the order of :data:`MOVE_ROWS`) of each move ``(d_row, d_col)`` between 8-neighbours."""
    table = np.full((3, 3), -1, dtype=np.int64)
    for k, (dr, dc) in enumerate(zip(MOVE_ROWS, MOVE_COLS)):
        table[dr + 1, dc + 1] = k
    index = table[np.asarray(d_row) + 1, np.asarray(d_col) + 1]
    if np.any(index < 0):
        raise ValueError("consecutive path cells must be distinct 8-neighbours")
    return index
