"""Landmark (ALT) heuristics for a grid a caller keeps and plans on many times (Goldberg &
Harrelson 2005, "Computing the shortest path: A* search meets graph theory").

A landmark ``l`` is a cell whose cost-to-go field (:class:`planner.fields.CostToGo`, a full
Dijkstra) is kept. On an **unoriented** costmap the moves are symmetric (a move and its
reverse read the same cells; corner cutting and the unknown/lethal rules too), so with
``hc(x)`` = c(x)/2 under ``cell_sum`` (0 under ``cost_distance``) the weights ``w'(u, v) =
w(u, v) + hc(u) − hc(v)`` — cell_sum: (c(u) + c(v))/2 — are symmetric and ``d(u, v) =
d'(u, v) + hc(v) − hc(u)``. With ``S_l(x) = d(x, l) + hc(x)`` (= d'(x, l) + const) the
triangle inequality of ``d'`` gives, for every landmark,

    d(v, t) ≥ |S_l(t) − S_l(v)| + hc(t) − hc(v),      d(s, v) ≥ |S_l(s) − S_l(v)| + hc(v) − hc(s),

each a consistent heuristic (|S_l(u) − S_l(v)| ≤ w'(u, v)); the search takes the largest over
the landmarks, max'ed with its distance heuristic (:func:`planner.seeding.landmark_potential`).
Oriented costmaps have direction-dependent moves (the reverse of a move reads another bin) and
get no landmarks.

**Storage and rounding.** ``S_l`` is kept as float32, one plane per landmark (``table[l·n + v]``),
scaled by ``1 − ε`` with ``ε`` = 8 · 2⁻²⁴ · max S / c_min: float32
rounding changes a difference of two values by at most 2 · 2⁻²⁴ · max S, and every w' is at
least c_min, so the scaled bound stays consistent. inf marks a cell no path joins to ``l``
(another component; blocked cells).

**Choice.** Farthest points: the first landmark is the passable cell first in row order (a
corner of the map's passable part), each next one the cell whose d' to the nearest landmark so
far is the largest.

**When.** A kept grid's :class:`planner.landmark_slot.LandmarkSlot` (:func:`building_slot`: what
``planner.planning.prepared`` gives a grid) counts its plans per (objective, moves, corner
rule); at the ``BUILD_AFTER``-th, on a grid whose costs are spread (:func:`pays`), it builds that
key's landmarks on a background thread, and plans use them once they are ready — a grid
prepared for one plan (``planner.plan``) never builds any, and no plan waits for them (the
builder thread runs at nice ``BUILD_NICE``). :data:`MAX_BYTES` bounds a
grid's tables: fewer landmarks on a larger map, none where not even :data:`MIN_LANDMARKS` fit.
"""

from __future__ import annotations

import math

import numpy as np

from planner.fields import CostToGo
from planner.grid import Grid
from planner.landmark_slot import BUILD_AFTER, LandmarkSlot, LandmarkTable
from planner.objectives import Objective
from planner.problem import SPREAD, SPREAD_SHARE

# Landmarks per table, at most (the search reads the best ACTIVE of them:
# planner.landmark_slot), and the fewest worth a table.
MAX_LANDMARKS = 8
MIN_LANDMARKS = 2
# Bytes of landmark tables one grid keeps: a 1024² map's 8 landmarks (32 MB).
MAX_BYTES = 32 * 2**20
# The smallest grid that builds landmarks: a smaller one's plans take a few ms at most (not a
# measured optimum: the gains were measured at 512² and 1024²).
MIN_CELLS = 256 * 256
# float32 keeps 24 significant bits
FLOAT32_UNIT = 2.0 ** -24


def landmark_count(cells: int) -> int:
    """Landmarks a grid of ``cells`` cells gets within :data:`MAX_BYTES` (0: none)."""
    count = min(MAX_LANDMARKS, MAX_BYTES // (4 * max(cells, 1)))
    return count if count >= MIN_LANDMARKS else 0


def pays(grid: Grid) -> bool:
    """Whether ``grid`` gets landmarks: unoriented, of :data:`MIN_CELLS` to :data:`MAX_BYTES`, costs spread
    (at least :data:`planner.problem.SPREAD_SHARE` of the sampled entries cost
    :data:`planner.problem.SPREAD` × c_min or more: where the distance heuristic sees little of
    the cost to go). On narrow costs (the service's 512² learned costmaps, [1.83, 1.91]) the
    distance heuristic is within a few per cent already: landmarks cut the expansions by a
    third there and cost more per expansion than that saved (docs/planner.md)."""
    return (grid.headings is None and MIN_CELLS <= grid.cell_count and landmark_count(grid.cell_count) > 0
            and math.isfinite(grid.min_cost)
            and grid.share_above(SPREAD * grid.min_cost) >= SPREAD_SHARE)


def build(grid: Grid, objective: Objective, connectivity: int, corner_cutting: bool,
          count: int | None = None) -> LandmarkTable | None:
    """The landmark table of ``grid`` (unoriented) under ``objective`` and the move rules:
    ``count`` landmarks (default :func:`landmark_count`), each one full Dijkstra; None for an
    oriented grid, a map too large, or no passable cell."""
    count = landmark_count(grid.cell_count) if count is None else count
    if grid.headings is not None or count < 1:
        return None
    blocked = grid.blocked_mask().reshape(-1)
    passable = np.flatnonzero(~blocked)
    if passable.size == 0:
        return None
    half = np.zeros(grid.cell_count)
    if not objective.geometric:
        half = 0.5 * np.where(blocked, 0.0, np.nan_to_num(grid.cost.astype(np.float64), nan=grid.unknown_cost))
    fields: list[np.ndarray] = []
    cells: list[int] = []
    nearest = np.full(grid.cell_count, np.inf)  # d' to the nearest landmark so far
    cell = int(passable[0])
    for _ in range(count):
        to_go = CostToGo(grid, (cell // grid.width, cell % grid.width), objective, connectivity,
                         corner_cutting).costs().reshape(-1)
        values = to_go + half  # S_l = d(x, l) + hc(x); inf where unreachable
        cells.append(cell)
        fields.append(values)
        nearest = np.minimum(nearest, np.where(np.isfinite(values), values - half[cell], np.inf))
        reach = np.where(np.isfinite(nearest), nearest, -1.0)
        cell = int(np.argmax(reach))
        if reach[cell] <= 0.0:  # every reachable cell is a landmark already
            break
    stack = np.stack(fields, axis=1)  # [n, L]
    finite = stack[np.isfinite(stack)]
    top = float(finite.max()) if finite.size else 0.0
    shrink = min(0.5, 8.0 * FLOAT32_UNIT * top / grid.min_cost) if math.isfinite(grid.min_cost) else 0.5
    values = (stack * (1.0 - shrink)).astype(np.float32).T.reshape(-1)  # landmark-major: see LandmarkTable
    return LandmarkTable(cells=np.asarray(cells, dtype=np.int64), values=values, geometric=objective.geometric)


def building_slot() -> LandmarkSlot:
    """The landmark slot of a grid its caller keeps: it builds with :func:`build` from the
    ``BUILD_AFTER``-th plan (default 2) where :func:`pays`; the build at nice ``BUILD_NICE``."""
    return LandmarkSlot(pays=pays, build=build, build_after=BUILD_AFTER)
