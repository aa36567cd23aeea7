"""A costmap made ready for search: validated once, never copied.

The compiled search (:mod:`planner.search`) reads the caller's ``[H, W]`` costmap in place
(raveled, flat index ``row·W + col``), applying the unknown and lethal rules at each read; the
only per-call pass over the map is :func:`_scan`, one read of every cell that checks the costs
(> 0) and finds the cheapest passable one (the A* heuristic's scale), taking the sample of the
costs the search's queue is chosen by in the same compiled call (:mod:`planner.cost_scan`).

An oriented costmap ``[K, H, W]`` becomes a *direction table*: for every cell the 8 costs of
moving in each of the 8 move directions (``planner.headings``: the heading bin of the move, or
the mean of two bins at a tie), stored side by side (``cost[8·i + k]``), so that a search step
reads one entry as for an unoriented map and the 8 entries of a cell share a cache line.

Risk (``risk = κ > 0`` with a ``sigma`` of the costmap's shape): every entry becomes
``mean + κ·σ`` before anything else; an entry whose mean or σ is unknown (NaN) is unknown, and
the unknown-cell policy applies to it as to any NaN cell. Failure-aware options (``p_stuck``)
transform the entries likewise (:mod:`planner.failure`).
"""

from __future__ import annotations

import math
import operator
from dataclasses import dataclass, field, replace
from functools import cached_property

import numpy as np
from numba import njit

from planner.cost_scan import SIGNED, lowest_and_sample, passable_max, sampled
from planner.errors import PlanningError
from planner.failure import FailureRule, failure_rule
from planner.landmark_slot import LandmarkSlot
from planner.search_rules import entry

# Indices are int32 in the compiled search.
MAX_CELLS = 2**31 - 1

# :attr:`Grid.sample` takes this many runs of this many consecutive entries: runs, not single
# entries, so that the sample reads few cache lines (4 096 scattered reads of a 1024² map took
# 0.26 ms, as long as the whole search on open terrain).
SAMPLE_RUNS, SAMPLE_RUN = 64, 16


@dataclass(frozen=True)
class Grid:
    """A validated costmap. ``cost`` is flat: the ``[H, W]`` costmap's own entries (float32
    or float64, the unknown and lethal rules applied when read: see :meth:`entry`), or an
    oriented costmap's direction table (8 entries per cell, the rules already applied).

    ``headings`` is K for an oriented costmap (``source`` is then the ``[K, H, W]`` costmap the
    table came from), else None. ``unknown_cost`` is what a NaN entry costs (inf: blocked),
    ``lethal`` the cost from which an entry is blocked (inf: none). ``min_cost`` is the cheapest
    passable entry. ``failure`` is the ``p_stuck`` rule the costs were made with
    (:mod:`planner.failure`), if any, and ``base`` the costs before it. ``taken_sample`` is
    :attr:`sample` when the costs check took it (None: taken when first asked for).
    ``landmarks`` holds the landmark tables a kept grid builds (:mod:`planner.landmarks`)."""

    cost: np.ndarray
    shape: tuple[int, int]
    min_cost: float
    headings: int | None = None
    source: np.ndarray | None = None
    unknown_cost: float = math.inf
    lethal: float = math.inf
    failure: FailureRule | None = None
    base: np.ndarray | None = None
    taken_sample: np.ndarray | None = field(default=None, repr=False, compare=False)
    landmarks: LandmarkSlot = field(default_factory=LandmarkSlot, repr=False, compare=False)

    @property
    def width(self) -> int:
        """Row length ``W`` of the flat index."""
        return self.shape[1]

    @property
    def cell_count(self) -> int:
        return self.shape[0] * self.shape[1]

    @cached_property
    def max_cost(self) -> float:
        """At least the dearest passable entry (after the unknown and lethal rules; -inf if
        none), made once per grid: a bucket queue's ring size. One SIMD reduction when every
        entry is below ``lethal`` (a finite ``unknown_cost`` counted as if present), else one
        compiled pass."""
        top = float(np.fmax.reduce(self.cost))
        if not (top < self.lethal):  # inf or lethal entries (or every entry NaN): skip them
            return float(passable_max(self.cost, self.unknown_cost, self.lethal))
        return max(top, self.unknown_cost) if self.unknown_cost < self.lethal else top

    @cached_property
    def sample(self) -> np.ndarray:
        """The passable entries (after the unknown and lethal rules) of :data:`SAMPLE_RUNS`
        evenly spread runs of :data:`SAMPLE_RUN` entries, sorted: the costs' spread without a
        pass over the map, made once per grid."""
        if self.taken_sample is not None:
            return self.taken_sample
        return sampled(self.cost, self.unknown_cost, self.lethal, SAMPLE_RUNS, SAMPLE_RUN)

    def share_above(self, level: float) -> float:
        """The share of passable entries at least ``level``, estimated from :attr:`sample` (0 if
        it has no passable entry)."""
        sample = self.sample
        return float(sample.size - sample.searchsorted(level)) / sample.size if sample.size else 0.0

    def quantile(self, q: float) -> float:
        """The ``q`` quantile (0..1) of the passable entries, estimated from :attr:`sample` (the
        lower of the two entries around it; inf if it has no passable entry)."""
        sample = self.sample
        return float(sample[int(q * (sample.size - 1))]) if sample.size else math.inf

    @property
    def stride(self) -> int:
        """Entries of ``cost`` per cell: 8 move directions (oriented) or 1."""
        return 1 if self.headings is None else 8

    def index(self, cell: tuple[int, int]) -> int:
        """Flat index of (row, col)."""
        return cell[0] * self.width + cell[1]

    def cells(self, indices: np.ndarray) -> np.ndarray:
        """``[K, 2]`` (row, col) of flat indices."""
        rows, cols = np.divmod(np.asarray(indices, dtype=np.int64), self.width)
        return np.stack([rows, cols], axis=1)

    def entry(self, value: float) -> float:
        """A raw costmap value after the unknown and lethal rules (inf: blocked)."""
        value = float(value)
        if math.isnan(value):
            value = self.unknown_cost
        return math.inf if value >= self.lethal else value

    def blocked(self, cell: tuple[int, int]) -> bool:
        """True when the cell is blocked in every heading bin."""
        return math.isinf(self.standing_cost(cell))

    def standing_cost(self, cell: tuple[int, int]) -> float:
        """The cell's cost for a robot that does not move: its cost, or (oriented) the cheapest
        over its K heading bins after the unknown and lethal rules; inf when blocked."""
        if self.source is None:
            return self.entry(self.cost[self.index(cell)])
        return min(self.entry(v) for v in self.source[:, cell[0], cell[1]])

    def blocked_mask(self) -> np.ndarray:
        """``[H, W]`` bool: the cells blocked in every heading bin (no move enters or leaves them)."""
        with np.errstate(invalid="ignore"):
            if self.headings is not None:
                return np.isinf(self.cost.reshape(-1, 8)).all(axis=1).reshape(self.shape)
            costs = np.where(np.isnan(self.cost), self.unknown_cost, self.cost)
            return ((costs >= self.lethal) | np.isinf(costs)).reshape(self.shape)

    def blocked_reason(self, cell: tuple[int, int]) -> str:
        """Why a blocked ``cell`` is blocked: the chance constraint, unknown, or its (lowest) cost
        at least lethal or infinite."""
        every = " in every heading bin" if self.headings is not None else ""
        rule = self.failure
        p_lowest = rule.constrains(cell) if rule is not None else None
        if rule is not None and p_lowest is not None:
            return f"infeasible under p_max = {rule.p_max:g}: its P(stuck) is {p_lowest:g}{every} (> p_max)"
        values = (self.cost[self.index(cell)].reshape(-1) if self.source is None
                  else self.source[:, cell[0], cell[1]]).astype(np.float64)
        if np.isnan(values).all():
            return f"unknown (NaN){every}"
        return f"impassable (cost {float(np.nanmin(values))}{every})"

    def padded(self) -> np.ndarray:
        """``[H + 2, W + 2]`` float64: the (unoriented) costs after the unknown and lethal rules,
        inf (blocked) around the map — the array :mod:`planner.traversal` integrates over."""
        out = np.full((self.shape[0] + 2, self.shape[1] + 2), np.inf)
        inner = self.cost.reshape(self.shape).astype(np.float64)
        inner = np.where(np.isnan(inner), self.unknown_cost, inner)
        out[1:-1, 1:-1] = np.where(inner >= self.lethal, np.inf, inner)
        return out

    def padded_layers(self) -> np.ndarray:
        """``[K, H + 2, W + 2]``: every heading bin's costs after the unknown and lethal rules, inf
        around the map (an unoriented grid: its :meth:`padded` costs as the one bin) — what
        :func:`planner.traversal.oriented_segment_cost` integrates over. float32 when the
        oriented costmap is float32 and ``unknown_cost`` is a float32 value (the same numbers)."""
        if self.source is None:
            return self.padded()[None]
        exact32 = math.isinf(self.unknown_cost) or float(np.float32(self.unknown_cost)) == self.unknown_cost
        dtype = np.float32 if self.source.dtype == np.float32 and exact32 else np.float64
        headings, height, width = self.source.shape
        out = np.full((headings, height + 2, width + 2), np.inf, dtype=dtype)
        with np.errstate(invalid="ignore"):
            inner = np.where(np.isnan(self.source), dtype(self.unknown_cost), self.source)
            out[:, 1:-1, 1:-1] = np.where(inner >= self.lethal, np.inf, inner)
        return out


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
    if array.dtype.kind not in "fiub":  # float, signed or unsigned integer, bool
        raise PlanningError(f"{name} must hold real numbers, got dtype {array.dtype}")
    if array.shape[-2] * array.shape[-1] * (8 if array.ndim == 3 else 1) > MAX_CELLS:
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


def prepare(costmap, *, unknown_cost=None, lethal=None, sigma=None, risk=None, p_stuck=None, p_max=None,
            failure_cost=None) -> Grid:
    """Validate ``costmap`` [H, W] or oriented [K, H, W] and mark its blocked cells.

    With ``risk = κ > 0`` every entry is first ``mean + κ·sigma`` (:func:`risk_costs`), then
    the failure-aware options on ``p_stuck`` apply (``p_max``, ``failure_cost``:
    :mod:`planner.failure`). NaN entries take ``unknown_cost`` when given, else they are
    blocked; then every entry whose cost is ``>= lethal`` (when given) or ``+inf`` is blocked.
    Every remaining entry must have a positive cost, else :class:`PlanningError` names the first
    offending cell.
    """
    array = as_array(costmap)
    unknown_cost = _option_cost("unknown_cost", unknown_cost)
    lethal = _option_cost("lethal", lethal)
    failure = failure_rule(p_stuck, array.shape, p_max, failure_cost)
    if array.dtype not in (np.float32, np.float64):
        array = array.astype(np.float64)
    return _grid_of(np.ascontiguousarray(risk_costs(array, sigma, risk)), unknown_cost, lethal, failure)


def _grid_of(array: np.ndarray, unknown_cost: float | None, lethal: float | None,
             failure: FailureRule | None) -> Grid:
    """The grid of ``array`` (mean + κσ already) after the failure rule (if any)."""
    unknown = np.inf if unknown_cost is None else unknown_cost
    limit = np.inf if lethal is None else lethal
    costs = np.ascontiguousarray(failure.costs(array)) if failure is not None else array
    base = array if failure is not None else None
    if costs.ndim == 3:
        return _prepare_oriented(costs, unknown_cost, unknown, limit, failure, base)
    flat = costs.reshape(-1)
    min_cost, n_bad, first_bad, sample = _scan(flat, unknown, limit)
    if n_bad:
        row, col = divmod(first_bad, costs.shape[1])
        raise PlanningError(f"costmap has {n_bad} cells with cost <= 0 (first at row {row}, "
                            f"col {col}: {costs[row, col]}); costs must be positive")
    return Grid(cost=flat, shape=(int(costs.shape[0]), int(costs.shape[1])), min_cost=min_cost,
                unknown_cost=unknown, lethal=limit, failure=failure, base=base, taken_sample=sample)


def without_constraint(grid: Grid) -> Grid:
    """``grid`` as it would be without its chance constraint ``p_max`` (the failure price kept):
    what tells a pair the constraint makes infeasible from one that has no path at all."""
    assert grid.failure is not None and grid.base is not None
    # p_max = 1 blocks nothing but keeps the rule acting: unknown P stays unknown
    return _grid_of(grid.base, None if math.isinf(grid.unknown_cost) else grid.unknown_cost,
                    None if math.isinf(grid.lethal) else grid.lethal, replace(grid.failure, p_max=1.0))


def _prepare_oriented(array: np.ndarray, unknown_cost: float | None, unknown: float, limit: float,
                      failure: FailureRule | None, base: np.ndarray | None) -> Grid:
    """The direction table of an oriented costmap ``[K, H, W]`` (see the module docstring)."""
    from planner.headings import move_bins

    headings, height, width = array.shape
    if np.fmin.reduce(array, axis=None) <= 0:  # fmin skips NaN: unknown entries are not bad
        with np.errstate(invalid="ignore"):
            bad = array <= 0
        k, row, col = np.unravel_index(int(np.argmax(bad)), bad.shape)
        raise PlanningError(f"costmap has {int(bad.sum())} entries with cost <= 0 (first at heading bin {k}, "
                            f"row {row}, col {col}: {array[k, row, col]}); costs must be positive")
    bins_a, bins_b = move_bins(headings)
    # A float32 costmap's table stays float32 (the search adds in float64 either way) unless an
    # entry needs more: the mean of two bins at a tie, or an unknown_cost that is no float32.
    exact32 = unknown_cost is None or float(np.float32(unknown_cost)) == unknown_cost
    dtype = np.float32 if array.dtype == np.float32 and exact32 and np.all(bins_a == bins_b) else np.float64
    table = np.empty(height * width * 8, dtype=dtype)
    min_cost = _fill_directions(array, table, bins_a, bins_b, unknown, limit)
    return Grid(cost=table, shape=(int(height), int(width)), min_cost=min_cost, headings=int(headings),
                source=array, unknown_cost=unknown, lethal=limit, failure=failure, base=base)


@njit(cache=True, nogil=True)
def _fill_directions(array, table, bins_a, bins_b, unknown_cost, lethal):
    """``table`` [H·W·8] ← the cost of each move direction of each cell after the unknown and
    lethal rules; returns the cheapest passable entry (inf if none)."""
    _, height, width = array.shape
    min_cost = np.inf
    for row in range(height):
        for col in range(width):
            cell = (row * width + col) * 8
            for k in range(8):
                a = entry(array[bins_a[k], row, col], unknown_cost, lethal)
                if bins_b[k] != bins_a[k]:
                    a = 0.5 * (a + entry(array[bins_b[k], row, col], unknown_cost, lethal))
                table[cell + k] = a  # exact: float32 only when every value is a float32
                min_cost = min(min_cost, a)
    return min_cost


def _scan(flat: np.ndarray, unknown: float, lethal: float) -> tuple[float, int, int, np.ndarray]:
    """The cheapest passable cost of ``flat`` after the unknown and lethal rules (inf if none),
    the number of entries <= 0 and the first one's index (-1 if none), and :attr:`Grid.sample`'s
    sample. One compiled pass in the common case (:func:`planner.cost_scan.lowest_and_sample`);
    the entries are read again only when one has its sign bit set (a cost <= 0 — then the
    error's details — or a NaN with the sign bit) or NaN cells could be the cheapest ones."""
    lowest, sample = lowest_and_sample(flat, unknown, lethal, SAMPLE_RUNS, SAMPLE_RUN)
    if lowest == SIGNED:
        lowest = float(np.fmin.reduce(flat))  # NaN only when every entry is
        if lowest <= 0:
            with np.errstate(invalid="ignore"):
                bad = flat <= 0
            return lowest, int(bad.sum()), int(np.argmax(bad)), sample
    cheapest = lowest if lowest < lethal else math.inf
    if unknown < min(cheapest, lethal) and (math.isnan(lowest) or np.isnan(flat).any()):
        cheapest = unknown
    return cheapest, 0, -1, sample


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


def endpoints(grid: Grid, start, goal) -> tuple[tuple[int, int], tuple[int, int]]:
    """``start`` and ``goal`` as in-map (row, col) cells that are not blocked in every bin,
    else :class:`PlanningError` saying which and why."""
    cells = as_cell("start", start, grid.shape), as_cell("goal", goal, grid.shape)
    for name, cell in zip(("start", "goal"), cells):
        if grid.blocked(cell):
            raise PlanningError(f"{name} {cell} is on a blocked cell: {grid.blocked_reason(cell)}")
    return cells
