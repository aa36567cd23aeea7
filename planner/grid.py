"""A costmap made ready for search: validated, blocked cells marked, padded with a blocked border.

The padding (one blocked cell all round) lets the compiled search step to any neighbour of a
flat index without bounds checks. Flat index of cell (row, col) is ``(row + 1)·W + col + 1``
with ``W = width + 2``.
"""

from __future__ import annotations

import math
import operator
from dataclasses import dataclass

import numpy as np
from numba import njit

from planner.errors import PlanningError

# Indices are int32 in the compiled search.
MAX_CELLS = 2**31 - 1


@dataclass(frozen=True)
class Grid:
    """A validated costmap: ``cost`` is float64 (float32 for a float32 costmap), flat, padded;
    ``inf`` marks a blocked cell."""

    cost: np.ndarray
    shape: tuple[int, int]
    min_cost: float

    @property
    def width(self) -> int:
        """Padded row length ``W``."""
        return self.shape[1] + 2

    def index(self, cell: tuple[int, int]) -> int:
        """Flat padded index of (row, col)."""
        return (cell[0] + 1) * self.width + cell[1] + 1

    def cells(self, indices: np.ndarray) -> np.ndarray:
        """``[K, 2]`` (row, col) of flat padded indices."""
        rows, cols = np.divmod(np.asarray(indices, dtype=np.int64), self.width)
        return np.stack([rows - 1, cols - 1], axis=1)

    def blocked(self, cell: tuple[int, int]) -> bool:
        return math.isinf(self.cost[self.index(cell)])


def _as_costmap(costmap) -> np.ndarray:
    try:
        array = np.asarray(costmap)
    except Exception as exc:  # ragged lists and the like
        raise PlanningError(f"costmap is not an array: {exc}") from None
    if array.ndim != 2:
        raise PlanningError(f"costmap must be a 2-D array, got {array.ndim}-D with shape {array.shape}")
    if array.size == 0:
        raise PlanningError(f"costmap is empty (shape {array.shape})")
    if not (np.issubdtype(array.dtype, np.floating) or np.issubdtype(array.dtype, np.integer)
            or array.dtype == np.bool_):
        raise PlanningError(f"costmap must hold real numbers, got dtype {array.dtype}")
    if (array.shape[0] + 2) * (array.shape[1] + 2) > MAX_CELLS:
        raise PlanningError(f"costmap of shape {array.shape} is too large (at most {MAX_CELLS} cells)")
    return array


def _option_cost(name: str, value) -> float | None:
    if value is None:
        return None
    try:
        value = float(value)
    except (TypeError, ValueError):
        raise PlanningError(f"{name} must be a number, got {value!r}") from None
    if math.isnan(value) or value <= 0:
        raise PlanningError(f"{name} must be positive (or inf), got {value}")
    return value


def prepare(costmap, *, unknown_cost=None, lethal=None) -> Grid:
    """Validate ``costmap`` [H, W] and mark its blocked cells.

    NaN cells take ``unknown_cost`` when given, else they are blocked; then every cell whose
    cost is ``>= lethal`` (when given) or ``+inf`` is blocked. Every remaining cell must have
    a positive cost, else :class:`PlanningError` names the first offending cell.
    """
    array = _as_costmap(costmap)
    unknown_cost = _option_cost("unknown_cost", unknown_cost)
    lethal = _option_cost("lethal", lethal)
    if array.dtype not in (np.float32, np.float64):
        array = array.astype(np.float64)
    # A float32 costmap (what cost models produce) stays float32 — half the memory, same
    # sums, since the search adds in float64 — unless unknown_cost needs more precision.
    exact32 = unknown_cost is None or float(np.float32(unknown_cost)) == unknown_cost
    dtype = np.float32 if array.dtype == np.float32 and exact32 else np.float64
    padded = np.empty((array.shape[0] + 2, array.shape[1] + 2), dtype=dtype)
    min_cost, n_bad, first_bad = _fill_padded(
        np.ascontiguousarray(array), padded, np.inf if unknown_cost is None else unknown_cost,
        np.inf if lethal is None else lethal)
    if n_bad:
        row, col = divmod(first_bad, array.shape[1])
        raise PlanningError(f"costmap has {n_bad} cells with cost <= 0 (first at row {row}, "
                            f"col {col}: {array[row, col]}); costs must be positive")
    return Grid(cost=padded.reshape(-1), shape=(int(array.shape[0]), int(array.shape[1])),
                min_cost=min_cost)


@njit(cache=True, nogil=True)
def _fill_padded(array, padded, unknown_cost, lethal):
    """``padded`` [H+2, W+2] ← ``array`` [H, W] with an inf border, NaN → unknown_cost,
    ≥ lethal → inf, in one pass. Returns the cheapest passable cost (inf if none), the number
    of cells ≤ 0 and the first one's flat index in ``array``."""
    height, width = array.shape
    padded[0, :] = np.inf
    padded[height + 1, :] = np.inf
    min_cost = np.inf
    n_bad = 0
    first_bad = -1
    for row in range(height):
        line = padded[row + 1]
        source = array[row]
        line[0] = np.inf
        line[width + 1] = np.inf
        for col in range(width):
            value = np.float64(source[col])
            # written as selects, not branches: NaN and lethal cells can be scattered at random
            value = unknown_cost if np.isnan(value) else value
            value = np.inf if value >= lethal else value
            line[col + 1] = value  # exact: float32 only when every value is a float32
            min_cost = min(min_cost, value)
            n_bad += value <= 0.0
    if n_bad:
        first_bad = int(np.argmax(padded[1:-1, 1:-1].ravel() <= 0.0))
    return min_cost, n_bad, first_bad


def as_cell(name: str, value, shape: tuple[int, int]) -> tuple[int, int]:
    """``value`` as an in-map (row, col) of ints, else :class:`PlanningError`."""
    try:
        row, col = value
        row, col = operator.index(row), operator.index(col)
    except (TypeError, ValueError):
        try:
            row_f, col_f = (float(v) for v in value)
        except (TypeError, ValueError):
            raise PlanningError(f"{name} must be a (row, col) pair of integers, got {value!r}") from None
        if not (row_f.is_integer() and col_f.is_integer()):
            raise PlanningError(f"{name} must be a (row, col) pair of integers, got {value!r}") from None
        row, col = int(row_f), int(col_f)
    if not (0 <= row < shape[0] and 0 <= col < shape[1]):
        raise PlanningError(f"{name} ({row}, {col}) is off the map (rows 0..{shape[0] - 1}, "
                            f"cols 0..{shape[1] - 1})")
    return row, col
