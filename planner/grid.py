"""A costmap made ready for search: validated, blocked cells marked, padded with a blocked border.

The padding (one blocked cell all round) lets the compiled search step to any neighbour of a
flat index without bounds checks. Flat index of cell (row, col) is ``(row + 1)·W + col + 1``
with ``W = width + 2``.

An oriented costmap ``[K, H, W]`` becomes a *direction table*: for every padded cell the 8
costs of moving in each of the 8 move directions (``planner.headings``: the heading bin of the
move, or the mean of two bins at a tie), stored side by side (``cost[8·i + k]``), so that a
search step reads one entry as for an unoriented map and the 8 entries of a cell share a cache
line or two.

Risk (``risk = κ > 0`` with a ``sigma`` of the costmap's shape): every entry becomes
``mean + κ·σ`` before anything else; an entry whose mean or σ is unknown (NaN) is unknown, and
the unknown-cell policy applies to it as to any NaN cell.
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
    ``inf`` marks a blocked cell (or, oriented, a blocked move direction).

    ``headings`` is K for an oriented costmap (``cost`` then holds 8 move-direction entries per
    cell, and ``source`` is the ``[K, H, W]`` costmap they came from, with ``unknown_cost`` and
    ``lethal`` the rules applied), else None. ``min_cost`` is the cheapest passable entry of
    ``cost``."""

    cost: np.ndarray
    shape: tuple[int, int]
    min_cost: float
    headings: int | None = None
    source: np.ndarray | None = None
    unknown_cost: float = math.inf
    lethal: float = math.inf

    @property
    def width(self) -> int:
        """Padded row length ``W``."""
        return self.shape[1] + 2

    @property
    def stride(self) -> int:
        """Entries of ``cost`` per cell: 8 move directions (oriented) or 1."""
        return 1 if self.headings is None else 8

    def index(self, cell: tuple[int, int]) -> int:
        """Flat padded index of (row, col)."""
        return (cell[0] + 1) * self.width + cell[1] + 1

    def cells(self, indices: np.ndarray) -> np.ndarray:
        """``[K, 2]`` (row, col) of flat padded indices."""
        rows, cols = np.divmod(np.asarray(indices, dtype=np.int64), self.width)
        return np.stack([rows - 1, cols - 1], axis=1)

    def blocked(self, cell: tuple[int, int]) -> bool:
        """True when the cell is blocked in every heading bin."""
        return math.isinf(self.standing_cost(cell))

    def standing_cost(self, cell: tuple[int, int]) -> float:
        """The cell's cost for a robot that does not move: its cost, or (oriented) the cheapest
        over its K heading bins after the unknown and lethal rules; inf when blocked."""
        if self.source is None:
            return float(self.cost[self.index(cell)])
        values = self.source[:, cell[0], cell[1]].astype(np.float64)
        values[np.isnan(values)] = self.unknown_cost
        values[values >= self.lethal] = np.inf
        return float(values.min())


def as_array(costmap, name: str = "costmap") -> np.ndarray:
    """``costmap`` as a real ``[H, W]`` or ``[K, H, W]`` array, else :class:`PlanningError`."""
    try:
        array = np.asarray(costmap)
    except Exception as exc:  # noqa: BLE001 - ragged lists and the like
        raise PlanningError(f"{name} is not an array: {exc}") from None
    if array.ndim not in (2, 3):
        raise PlanningError(f"{name} must be a 2-D array [H, W] or a 3-D array [K, H, W] (oriented), got "
                            f"{array.ndim}-D with shape {array.shape}")
    if array.size == 0:
        raise PlanningError(f"{name} is empty (shape {array.shape})")
    if not (np.issubdtype(array.dtype, np.floating) or np.issubdtype(array.dtype, np.integer)
            or array.dtype == np.bool_):
        raise PlanningError(f"{name} must hold real numbers, got dtype {array.dtype}")
    if (array.shape[-2] + 2) * (array.shape[-1] + 2) * (8 if array.ndim == 3 else 1) > MAX_CELLS:
        raise PlanningError(f"{name} of shape {array.shape} is too large (at most {MAX_CELLS} entries)")
    return array


def risk_costs(mean: np.ndarray, sigma, risk) -> np.ndarray:
    """``mean + risk·sigma`` (``risk = κ >= 0``; NaN where either is NaN); ``mean`` itself when
    ``risk`` is 0 or None. ``sigma`` must have ``mean``'s shape and no negative value."""
    try:
        risk = 0.0 if risk is None else float(risk)
    except (TypeError, ValueError):
        raise PlanningError(f"risk must be a number (κ >= 0), got {risk!r}") from None
    if not (math.isfinite(risk) and risk >= 0):
        raise PlanningError(f"risk must be a finite number >= 0, got {risk}")
    if sigma is None:
        if risk > 0:
            raise PlanningError(f"risk = {risk:g} needs sigma, the costmap's standard deviation "
                                "(this costmap has none)")
        return mean
    sigma = as_array(sigma, "sigma")
    if sigma.shape != mean.shape:
        raise PlanningError(f"sigma has shape {sigma.shape}, the costmap {mean.shape}; they must match")
    if risk == 0:
        return mean
    dtype = np.float32 if mean.dtype == np.float32 and sigma.dtype == np.float32 else np.float64
    with np.errstate(invalid="ignore"):
        if np.any(sigma < 0):
            raise PlanningError("sigma must be >= 0 (NaN where unknown)")
        return (mean.astype(dtype, copy=False) + dtype(risk) * sigma.astype(dtype, copy=False))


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


def prepare(costmap, *, unknown_cost=None, lethal=None, sigma=None, risk=None) -> Grid:
    """Validate ``costmap`` [H, W] or oriented [K, H, W] and mark its blocked cells.

    With ``risk = κ > 0`` every entry is first ``mean + κ·sigma`` (:func:`risk_costs`). NaN
    entries take ``unknown_cost`` when given, else they are blocked; then every entry whose
    cost is ``>= lethal`` (when given) or ``+inf`` is blocked. Every remaining entry must have
    a positive cost, else :class:`PlanningError` names the first offending cell.
    """
    array = as_array(costmap)
    unknown_cost = _option_cost("unknown_cost", unknown_cost)
    lethal = _option_cost("lethal", lethal)
    if array.dtype not in (np.float32, np.float64):
        array = array.astype(np.float64)
    array = risk_costs(array, sigma, risk)
    # A float32 costmap (what cost models produce) stays float32 — half the memory, same
    # sums, since the search adds in float64 — unless unknown_cost needs more precision.
    exact32 = unknown_cost is None or float(np.float32(unknown_cost)) == unknown_cost
    dtype = np.float32 if array.dtype == np.float32 and exact32 else np.float64
    if array.ndim == 3:
        return _prepare_oriented(np.ascontiguousarray(array), dtype, unknown_cost, lethal)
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


def _prepare_oriented(array: np.ndarray, dtype, unknown_cost: float | None, lethal: float | None) -> Grid:
    """The direction table of an oriented costmap ``[K, H, W]`` (see the module docstring)."""
    from planner.headings import move_bins

    headings, height, width = array.shape
    if np.fmin.reduce(array, axis=None) <= 0:  # fmin skips NaN: unknown entries are not bad
        with np.errstate(invalid="ignore"):
            bad = array <= 0
        k, row, col = np.unravel_index(int(np.argmax(bad)), bad.shape)
        raise PlanningError(f"costmap has {int(bad.sum())} entries with cost <= 0 (first at heading bin {k}, "
                            f"row {row}, col {col}: {array[k, row, col]}); costs must be positive")
    unknown = np.inf if unknown_cost is None else unknown_cost
    limit = np.inf if lethal is None else lethal
    bins_a, bins_b = move_bins(headings)
    if np.any(bins_a != bins_b):
        dtype = np.float64  # the mean of two float32 bins need not be a float32
    table = np.empty((height + 2) * (width + 2) * 8, dtype=dtype)
    min_cost = _fill_directions(array, table, bins_a, bins_b, unknown, limit)
    return Grid(cost=table, shape=(int(height), int(width)), min_cost=min_cost, headings=int(headings),
                source=array, unknown_cost=unknown, lethal=limit)


@njit(cache=True, nogil=True, inline="always")
def _entry(value, unknown_cost, lethal):
    """One costmap entry after the unknown and lethal rules (inf: blocked). Written as selects,
    not branches: NaN and lethal cells can be scattered at random."""
    value = np.float64(value)
    value = unknown_cost if np.isnan(value) else value
    return np.inf if value >= lethal else value


@njit(cache=True, nogil=True)
def _fill_directions(array, table, bins_a, bins_b, unknown_cost, lethal):
    """``table`` [(H+2)·(W+2)·8] ← the cost of each move direction of each padded cell (inf on
    the border); returns the cheapest passable entry (inf if none)."""
    _, height, width = array.shape
    padded_width = width + 2
    min_cost = np.inf
    for i in range(padded_width * 8):
        table[i] = np.inf
        table[(height + 1) * padded_width * 8 + i] = np.inf
    for row in range(height):
        base = (row + 1) * padded_width * 8
        for k in range(8):
            table[base + k] = np.inf
            table[base + (width + 1) * 8 + k] = np.inf
        for col in range(width):
            cell = base + (col + 1) * 8
            for k in range(8):
                a = _entry(array[bins_a[k], row, col], unknown_cost, lethal)
                if bins_b[k] != bins_a[k]:
                    a = 0.5 * (a + _entry(array[bins_b[k], row, col], unknown_cost, lethal))
                table[cell + k] = a  # exact: float32 only when every value is a float32
                min_cost = min(min_cost, a)
    return min_cost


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
            value = _entry(source[col], unknown_cost, lethal)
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
