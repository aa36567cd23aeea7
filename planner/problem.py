"""One grid search problem — a prepared costmap, an objective and the move rules — as the
compiled kernels (:mod:`planner.search`) take it, and the paths read back from their state."""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from planner import search, search_rules
from planner.buckets import ring_size
from planner.buffers import SearchState
from planner.grid import Grid
from planner.landmark_slot import LandmarkTable
from planner.objectives import Objective

# The heuristic is shrunk by this factor so that float rounding in the accumulated costs can
# never make it exceed the true cost-to-go (it stays admissible and consistent in floats).
HEURISTIC_SAFETY = 1.0 - 1e-12

# A bidirectional search stays on one side until the other's next key is lower by this many
# times the cheapest cost. On buckets (spread costs) long stretches on one side measured a few
# per cent faster than strict alternation (the sides' branches predictable); on heaps, which
# A* keeps for open terrain, strict alternation expands 2-7 × fewer cells there
# (docs/performance.md), so heaps alternate by key.
SIDE_SLACK = 64.0
HEAP_SLACK = 0.0

# Dinitz buckets (planner.buckets) are exact when every reduced move cost is at least their
# width: a move costs at least c_min per unit of heuristic distance, the potential (weights
# summing to 1 in every mode) changes by at most h_scale per unit, so buckets of
# (c_min − h_scale) less this relative margin (against rounding in keys up to ~1e6 widths).
BUCKET_MARGIN = 1.0 - 1e-6
# A* keeps the full heuristic, on heaps, where fewer than SPREAD_SHARE of the (sampled) entries
# cost SPREAD × c_min or more (open terrain, and narrow costs such as a learned costmap's): there
# the heuristic sees most of the cost to go and the shrunk one of buckets expands more than the
# queue saves (docs/performance.md, round 6: 512² plans of up to 50 m, costs in [1, 1.3] 4.3
# against 6.3 ms on buckets). Elsewhere it takes buckets.
SPREAD, SPREAD_SHARE = 2.0, 0.5
# ... except for long plans (start and goal at least LONG_PLAN cells apart, Chebyshev) off open
# terrain (fewer than OPEN_SHARE of the sampled entries at c_min): a search that long expands so
# much that the buckets' saving per entry outweighs the extra expansions of their shrunk
# heuristic (docs/performance.md, round 7: 1024² maps uniform [1, 1.5), [2, 5) and smooth
# [1, 1.3], none of them the bench's; their summed time on buckets over heaps 0.92 (cell_sum)
# and 0.93 (cost_distance) at 512 cells, 0.98-1.03 at 256-384, 1.2-1.9 under 256, 0.61-0.88
# corner to corner). Open terrain keeps the heaps (there the full heuristic expands 10-20 ×
# fewer cells).
LONG_PLAN, OPEN_SHARE = 512, 0.9
# On buckets A* scales its heuristic to α·c_min (buckets of the rest), α = c_min over the
# costs' sampled low quantile QUANTILE, within [ALPHA_MIN, ALPHA_MAX]: the closer the cheap
# cells a path runs through are to c_min, the more of the cost to go the heuristic sees
# (docs/performance.md: chosen on 1024² maps other than the bench's).
QUANTILE = 0.1
ALPHA_MIN, ALPHA_MAX = 0.5, 0.8
# Buckets a side's ring may have (costs spread over more than ~1 000 × c_min: the heap).
MAX_RING = 1 << 12


def alpha(grid: Grid) -> float:
    """The share of ``c_min`` A*'s heuristic keeps on buckets: ``c_min`` over the sampled
    :data:`QUANTILE` of the costs, within [:data:`ALPHA_MIN`, :data:`ALPHA_MAX`]."""
    return min(ALPHA_MAX, max(ALPHA_MIN, grid.min_cost / grid.quantile(QUANTILE)))


@dataclass(frozen=True)
class Queue:
    """A search's open lists: the heuristic's scale ``h_scale``, for buckets their width
    ``delta`` (0: heaps) and ``ring`` (buckets per side), and the bidirectional side ``slack``
    in units of ``c_min``."""

    h_scale: float
    delta: float = 0.0
    ring: int = 1
    slack: float = HEAP_SLACK


@dataclass(frozen=True)
class GridProblem:
    """``grid`` searched under ``objective`` with ``connectivity`` 4 or 8 moves and
    ``corner_cutting`` (a diagonal move needs only its target passable, else both axial cells
    it passes too)."""

    grid: Grid
    objective: Objective
    connectivity: int
    corner_cutting: bool

    @property
    def rules(self) -> tuple:
        """The kernels' leading arguments: cost, stride, height, width, moves, corner cutting,
        geometric, unknown cost, lethal."""
        grid = self.grid
        return (grid.cost, grid.stride, grid.shape[0], grid.shape[1], self.connectivity,
                self.corner_cutting, self.objective.geometric, grid.unknown_cost, grid.lethal)

    @property
    def virtual_start(self) -> bool:
        """Oriented cell_sum: the start's cost depends on the first move (see :mod:`planner.search`)."""
        return self.grid.headings is not None and not self.objective.geometric

    def start_term(self, start: int) -> float:
        """What a path pays for its start cell before any move: c[s] (unoriented cell_sum), else 0
        (cost_distance; oriented cell_sum pays it on the first move)."""
        if self.objective.geometric or self.virtual_start:
            return 0.0
        return self.grid.entry(self.grid.cost[start])

    @property
    def heuristic_kind(self) -> int:
        return self.objective.heuristic_kind(self.connectivity)

    @property
    def heuristic_scale(self) -> float:
        """``c_min`` (shrunk by :data:`HEURISTIC_SAFETY`): every move costs at least that per
        unit of the heuristic distance."""
        return self.grid.min_cost * HEURISTIC_SAFETY

    def queue(self, heuristic: bool, buckets: bool = True, reach: int = 0) -> Queue:
        """The open lists of a search with (A*) or without (Dijkstra) the heuristic: buckets
        where they are exact and the ring is small, the heuristic shrunk to :func:`alpha` for
        them, except A* on costs little spread above ``c_min`` (:data:`SPREAD`) when the plan
        is short (``reach``: the start–goal Chebyshev distance in cells, under
        :data:`LONG_PLAN`) or the terrain open (:data:`OPEN_SHARE`): there heaps and the full
        heuristic, sides alternating by key. Not ``buckets``: the heap kernel as it was before
        buckets (long stretches per side), the baseline bench/plan.py times."""
        grid = self.grid
        if not math.isfinite(grid.min_cost):  # no entry a move reads is passable (an oriented map passable
            return Queue(0.0)                 # only in bins no move reads): no move to order or estimate
        full = self.heuristic_scale if heuristic else 0.0
        if not buckets:
            return Queue(full, slack=SIDE_SLACK)
        if heuristic and grid.share_above(SPREAD * grid.min_cost) < SPREAD_SHARE and (
                reach < LONG_PLAN or grid.share_above(grid.min_cost * (1 + 1e-9)) <= 1 - OPEN_SHARE):
            return Queue(full)
        for share in (alpha(grid), ALPHA_MIN):  # the narrower buckets of a large α may need too long a ring
            h_scale = share * full
            delta = (grid.min_cost - h_scale) * BUCKET_MARGIN
            # a side's open keys span one move (a seed: two cells) and the potential's change
            spread = 2.0 * search_rules.SQRT2 * (grid.max_cost + h_scale) + delta
            ring = ring_size(spread, delta) if delta > 0 and np.isfinite(spread) else MAX_RING + 1
            if ring <= MAX_RING:
                return Queue(h_scale, delta, ring, SIDE_SLACK)
        return Queue(full)

    def one_cell_cost(self, cell: tuple[int, int]) -> float:
        """The cost of the path that stays at ``cell``: its cheapest bin (cell_sum), 0 (cost_distance)."""
        return 0.0 if self.objective.geometric else self.grid.standing_cost(cell)

    def drive(self, state: SearchState, mode: int, start: int, goal: int, first: bool, best: np.ndarray,
              budget: int, queue: Queue, wt: float = 0.0, wo: float = 0.0,
              landmarks: LandmarkTable | None = None) -> np.ndarray:
        """:func:`planner.search.drive` on ``state``: up to ``budget`` expansions (opening the search
        when ``first``; ``queue`` the same in every call of one search, heaps with ``landmarks``);
        the path's ``[K, 2]`` cells once found (forward and bidirectional modes)."""
        grid = self.grid
        marks, aims = search.NO_MARKS, search.NO_AIMS
        if landmarks is not None:
            marks, aims = landmarks.values, landmarks.aims(goal, start, (grid.entry(grid.cost[goal]),
                                                                          grid.entry(grid.cost[start])))
        used = grid.cell_count * (2 if mode == search_rules.BOTH else 1)  # a pooled state may be larger
        cells, hnode, hkey = search.drive(
            grid.cost, grid.stride, grid.shape[0], grid.shape[1], self.connectivity, self.corner_cutting,
            self.objective.geometric, grid.unknown_cost, grid.lethal, mode, start, goal, self.virtual_start,
            self.start_term(start), first, state.gen, state.records[:used], state.blocks, state.hnode, state.hkey,
            state.bucket_heads(queue.ring), state.info,
            self.heuristic_kind, queue.h_scale, wt, wo, queue.slack * grid.min_cost, best, budget, queue.delta,
            marks, aims)
        state.keep_heap(hnode, hkey)
        return cells
