"""What a search reads of a kept grid's landmarks, and where a grid keeps them: :class:`LandmarkTable`
and :class:`LandmarkSlot` (one per :class:`planner.grid.Grid`: it counts the grid's plans and
starts a build in the background). The landmarks' bound, their choice and their build are
:mod:`planner.landmarks`; this module imports no search, so that the grid can hold its slot
while the build runs searches on grids.
"""

from __future__ import annotations

import os
import threading
from collections.abc import Callable
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any

import numpy as np

if TYPE_CHECKING:
    from planner.objectives import Objective

    # (the grid is a planner.grid.Grid: not named, since the grid module imports this one)
    Builder = Callable[[Any, Objective, int, bool], "LandmarkTable | None"]

# Landmarks a search reads: those of the best bounds between its start and goal (the first
# adds ~90 ns per expansion, each further one ~30; 4 measured best of 1, 2, 4, 8 on random 512²
# maps: docs/planner.md).
ACTIVE = 4
# The plan (per key) of a grid that starts building its landmarks: the second, so that a grid
# planned once never pays.
BUILD_AFTER = 2
# The builder thread's nice value: it takes the cores the plans leave idle.
BUILD_NICE = 19


@dataclass(frozen=True)
class LandmarkTable:
    """Landmarks of one grid under one objective and move rules: ``cells`` [L] flat indices,
    ``values`` [L·n] float32, landmark-major (``S_l`` scaled, see the module docstring; inf:
    unreachable; a search reads only a few landmarks, whose planes then share the caches) and
    ``geometric`` (cost_distance: no half costs)."""

    cells: np.ndarray
    values: np.ndarray
    geometric: bool

    @property
    def count(self) -> int:
        return int(self.cells.size)

    @property
    def nbytes(self) -> int:
        return int(self.values.nbytes + self.cells.nbytes)

    def aims(self, target: int, origin: int, entries: tuple[float, float], active: int | None = None) -> np.ndarray:
        """``[3, A + 1]``, the kernels' ``aims`` (:func:`planner.seeding.landmark_potential`) for
        the ``active`` (default :data:`ACTIVE`) landmarks of the best bound between ``origin`` and
        ``target`` (those joined to both): their values at ``target`` (row 0) and ``origin`` (row
        1), each row followed by the cell's half cost (``entries``: the two cells' entry costs,
        ``Grid.entry``), and their offsets in :attr:`values` (row 2)."""
        active = ACTIVE if active is None else active
        n = self.values.size // self.count  # the grid's cells
        at_target = self.values[target::n].astype(np.float64)
        at_origin = self.values[origin::n].astype(np.float64)
        joined = np.isfinite(at_target) & np.isfinite(at_origin)
        bounds = np.full(at_target.size, -1.0)
        bounds[joined] = np.abs(at_target[joined] - at_origin[joined])  # inf - inf would warn
        picks = np.argsort(-bounds, kind="stable")[:min(active, int(joined.sum()))]
        out = np.empty((3, picks.size + 1))
        out[0, :-1], out[1, :-1], out[2, :-1] = at_target[picks], at_origin[picks], picks * n
        out[0, -1], out[1, -1] = (0.0, 0.0) if self.geometric else (0.5 * entries[0], 0.5 * entries[1])
        out[2, -1] = 0.0
        return out



class LandmarkSlot:
    """A grid's landmark tables by (objective name, connectivity, corner cutting), built in the
    background by ``build`` from a key's ``build_after``-th plan on a grid that ``pays``
    (:meth:`for_plan`; without ``build``: never, a grid that plans without landmarks — the
    default of :class:`planner.grid.Grid`; :func:`planner.landmarks.building_slot` gives the
    builder's). Thread-safe."""

    def __init__(self, pays: Callable[[Any], bool] | None = None, build: Builder | None = None,
                 build_after: int = BUILD_AFTER) -> None:
        self.pays = pays
        self.build = build
        self.build_after = build_after
        self._lock = threading.Lock()
        self._plans: dict[tuple, int] = {}
        self._tables: dict[tuple, LandmarkTable | None] = {}
        self._builders: dict[tuple, threading.Thread] = {}

    @property
    def nbytes(self) -> int:
        with self._lock:
            return sum(table.nbytes for table in self._tables.values() if table is not None)

    def for_plan(self, grid: Any, objective: Objective, connectivity: int,
                 corner_cutting: bool) -> LandmarkTable | None:
        """Count a plan on ``grid`` under this key; the key's table if it is ready (None until
        then, and for grids that get none), starting its build at the key's
        ``build_after``-th plan."""
        key = (objective.name, connectivity, corner_cutting)
        with self._lock:
            if key in self._tables:
                return self._tables[key]
            plans = self._plans.get(key, 0) + 1
            self._plans[key] = plans
            if self.build is None or self.pays is None or plans < self.build_after or key in self._builders \
                    or not self.pays(grid):
                return None
            builder = threading.Thread(target=self._build, args=(key, grid, objective, connectivity, corner_cutting),
                                       name="terrex-landmarks", daemon=True)
            self._builders[key] = builder
        builder.start()
        return None

    def _build(self, key: tuple, grid: Any, objective: Objective, connectivity: int, corner_cutting: bool) -> None:
        assert self.build is not None  # (for_plan starts no builder without it)
        try:  # the build yields to the plans: a Linux thread has a nice value of its own
            os.setpriority(os.PRIO_PROCESS, threading.get_native_id(), BUILD_NICE)
        except (AttributeError, OSError):  # not Linux, or not allowed: at the process's priority
            pass
        try:
            table = self.build(grid, objective, connectivity, corner_cutting)
        except Exception:  # noqa: BLE001 - a failed build leaves the plans as they are (no landmarks)
            table = None
        with self._lock:
            self._tables[key] = table

    def wait(self, timeout: float | None = None) -> None:
        """Wait for the builds started so far (tests, benches)."""
        with self._lock:
            builders = list(self._builders.values())
        for builder in builders:
            builder.join(timeout)
