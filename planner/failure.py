"""Failure-aware planning: a ``p_stuck`` layer — P(the robot does not get through), per cell
and heading bin — bounds or prices what a plan risks.

``p_stuck`` has the costmap's shape (``[H, W]`` or oriented ``[K, H, W]``; a heading-free ``[H, W]`` or
``[1, H, W]`` layer holds for every bin of an oriented costmap), values in [0, 1],
NaN where unknown. Two options act on it, entry by entry, before the unknown and lethal rules
(so every reading rule of docs/planner.md applies unchanged, as it does to ``lethal``):

- **chance constraint** ``p_max``: an entry whose P exceeds ``p_max`` is blocked;
- **expected cost of failure** ``failure_cost`` = λ >= 0: every entry costs
  ``c + λ·P/(1 − P)`` — λ times the expected number of failures before getting through, if
  each try fails with probability P (P = 1: blocked).

With either option an entry whose P is unknown is unknown (the unknown-cell policy:
``unknown_cost`` or blocked), as for σ. Whether given with an option or alone, ``p_stuck``
gives every path its probability of getting through (:func:`probability_through`).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from planner.errors import PlanningError


@dataclass(frozen=True)
class FailureRule:
    """A checked ``p_stuck`` layer (float64, the costmap's shape) and the options acting on it
    (``p_max`` None: no constraint; ``failure_cost`` 0: no price)."""

    p_stuck: np.ndarray
    p_max: float | None = None
    failure_cost: float = 0.0

    @property
    def acts(self) -> bool:
        """Whether the layer changes the costs (else it only reports ``p_through``)."""
        return self.p_max is not None or self.failure_cost > 0

    def costs(self, costs: np.ndarray) -> np.ndarray:
        """``costs`` (the costmap's shape) with the rule applied: blocked (inf) where P > p_max,
        ``+ λ·P/(1 − P)`` elsewhere, NaN (unknown) where P is unknown."""
        if not self.acts:
            return costs
        p = self.p_stuck
        with np.errstate(divide="ignore", invalid="ignore"):
            out = costs.astype(np.float64)
            if self.failure_cost > 0:
                out = out + self.failure_cost * np.where(p < 1.0, p / (1.0 - p), np.inf)
            if self.p_max is not None:
                out = np.where(p > self.p_max, np.inf, out)
        return np.where(np.isnan(p), np.nan, out)

    def constrains(self, cell: tuple[int, int]) -> float | None:
        """The lowest P of ``cell`` over its bins when every bin of it exceeds ``p_max`` (the
        constraint alone blocks it), else None."""
        if self.p_max is None:
            return None
        values = self.p_stuck[..., cell[0], cell[1]].reshape(-1)
        if np.all(values > self.p_max):
            return float(values.min())
        return None


def failure_rule(p_stuck, shape: tuple[int, ...], p_max=None, failure_cost=None) -> FailureRule | None:
    """The checked rule for a costmap of ``shape``; None when neither ``p_stuck`` nor an option is
    given. :class:`PlanningError` for a bad layer (shape, values outside [0, 1]) or option, or an
    option without the layer."""
    if p_max is not None:
        try:
            p_max = float(p_max)
        except (TypeError, ValueError):
            raise PlanningError(f"p_max must be a probability in [0, 1], got {p_max!r}") from None
        if not 0.0 <= p_max <= 1.0:
            raise PlanningError(f"p_max must be a probability in [0, 1], got {p_max}")
    if failure_cost is not None:
        try:
            failure_cost = float(failure_cost)
        except (TypeError, ValueError):
            raise PlanningError(f"failure_cost must be a number (λ >= 0), got {failure_cost!r}") from None
        if not (math.isfinite(failure_cost) and failure_cost >= 0):
            raise PlanningError(f"failure_cost must be a finite number >= 0, got {failure_cost}")
    if p_stuck is None:
        if p_max is not None or failure_cost:
            raise PlanningError("p_max and failure_cost need p_stuck, the costmap's P(not traversable) layer")
        return None
    try:
        p = np.asarray(p_stuck, dtype=np.float64)
    except (TypeError, ValueError):
        raise PlanningError("p_stuck must be an array of probabilities (NaN where unknown)") from None
    heading_free = p.ndim == 2 or (p.ndim == 3 and p.shape[0] == 1)
    if heading_free and p.shape[-2:] == tuple(shape)[-2:]:
        # one P per cell holds for every heading of an oriented costmap (a map-frame classifier's)
        p = np.ascontiguousarray(np.broadcast_to(p.reshape(p.shape[-2:]), tuple(shape)))
    if p.shape != tuple(shape):
        raise PlanningError(f"p_stuck has shape {p.shape}, the costmap {tuple(shape)}; they must match")
    with np.errstate(invalid="ignore"):
        if np.any((p < 0) | (p > 1)):
            raise PlanningError("p_stuck must hold probabilities in [0, 1] (NaN where unknown)")
    return FailureRule(p_stuck=p, p_max=p_max, failure_cost=failure_cost or 0.0)


def probability_through(p_stuck: np.ndarray, cells: np.ndarray) -> tuple[float, int]:
    """(Π (1 − P), number of cells with P unknown) over the path ``cells`` [N, 2]: each cell
    once, start and goal included, its P read as ``cell_sum`` charges its cost — unoriented,
    the cell's; oriented, the bin of the move entering it, the start in the first move's bin
    (the mean of two bins at a tie), a one-cell path its lowest bin. Unknown factors are left
    out of the product (and counted)."""
    from planner.objectives import visited_costs

    cells = np.asarray(cells, dtype=np.int64).reshape(-1, 2)
    if len(cells) == 0:
        return 0.0, 0
    p = visited_costs(p_stuck, cells)
    known = ~np.isnan(p)
    return float(np.prod(1.0 - p[known])), int((~known).sum())
