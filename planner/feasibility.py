"""A search's answer under a ``p_stuck`` rule (:mod:`planner.failure`): a found path with its
probability of getting through, or a pair refused as infeasible under ``p_max`` — told apart
from a pair with no path at all by searching again without the constraint."""

from __future__ import annotations

from dataclasses import replace

from planner.errors import PlanningError
from planner.failure import probability_through
from planner.grid import without_constraint


def account(grid, path, start: tuple[int, int], goal: tuple[int, int], exhausted: bool, reachable):
    """``path`` with its ``p_through`` when ``grid`` carries a ``p_stuck`` rule. When the search
    ran dry (``exhausted``) under a chance constraint and ``reachable(grid)`` finds a path on the
    grid without it, the pair is infeasible under ``p_max``: :class:`PlanningError` says so
    (such a pair is never answered with a path, nor as a plain "no path")."""
    rule = grid.failure
    if rule is None:
        return path
    if path.found:
        p, unknown = probability_through(rule.p_stuck, path.cells)
        return replace(path, p_through=p, p_unknown=unknown)
    if exhausted and rule.p_max is not None and reachable(without_constraint(grid)):
        raise PlanningError(f"the pair {start} → {goal} is infeasible under p_max = {rule.p_max:g}: no path "
                            "between them keeps every step's P(stuck) <= p_max (there is one without the "
                            "constraint)")
    return path
