"""The options of a plan, written once: :class:`PlanOptions`.

:func:`planner.plan` takes them (``options=PlanOptions(...)``, or its fields as keywords); the
``terrex plan`` flags, the HTTP request schema (``PlanIn``) and the OMPL worker processes' arguments
are derived from this class: each field's type, default, choices, lower bound and help text are
declared once, on the field (:func:`option`, read back with :func:`option_specs`). A new
option is one field here (and its use in a method or objective); the CLI and the service get it.

Numpy-only (no search code), so that ``terrex --help`` builds its parser without numba.
"""

from __future__ import annotations

import functools
import math
import operator
from dataclasses import dataclass, field, fields
from typing import Any

from planner.errors import PlanningError
from planner.objectives import OBJECTIVES


@dataclass(frozen=True)
class OptionSpec:
    """How an option is given: its ``name``, Python ``kind`` (``str``, ``int``, ``float``,
    ``bool``), ``default``, ``choices`` (None: any), lower bound ``minimum`` (exclusive with
    ``above``; None: none), upper bound ``maximum`` (inclusive; None: none), ``help`` text (for
    people: CLI help, API description) and ``metavar`` (how the CLI shows its value)."""

    name: str
    kind: type
    default: Any
    help: str
    choices: tuple | None = None
    minimum: float | None = None
    above: bool = False
    metavar: str | None = None
    maximum: float | None = None

    @property
    def optional(self) -> bool:
        """Whether None is a value (the option has no default value of its own)."""
        return self.default is None


def option(default: Any, help: str, *, kind: type, choices: tuple | None = None, minimum: float | None = None,
           above: bool = False, metavar: str | None = None, maximum: float | None = None) -> Any:
    """A :class:`PlanOptions` field with its :class:`OptionSpec` (see there)."""
    return field(default=default, metadata={"spec": dict(kind=kind, help=help, choices=choices, minimum=minimum,
                                                         above=above, metavar=metavar, maximum=maximum)})


@dataclass(frozen=True)
class PlanOptions:
    """Every option of a plan (docs/planner.md has the semantics); checked when made."""

    method: str = option("astar", "astar (default), dijkstra, or ompl:bitstar, ompl:rrtstar, ... (continuous)",
                         kind=str, metavar="METHOD")
    objective: str | None = option(
        None, "cell_sum: sum of the visited cells' costs (SPEC Eq. 2, default for grid methods); cost_distance: "
              "step length x mean cost of its two cells (default for ompl:* methods)", kind=str, choices=OBJECTIVES)
    connectivity: int = option(8, "grid neighbours (default 8)", kind=int, choices=(4, 8))
    corner_cutting: bool = option(True, "allow a diagonal step past a blocked axial neighbour (default: allowed)",
                                  kind=bool)
    unknown_cost: float | None = option(None, "cost of unknown (NaN) cells (default: impassable)", kind=float,
                                        minimum=0, above=True, metavar="X")
    lethal: float | None = option(None, "cells costing this or more are impassable", kind=float, minimum=0,
                                  above=True, metavar="X")
    time_limit: float | None = option(None, "seconds the search may take (OMPL default 1; grid: none)", kind=float,
                                      minimum=0, above=True, metavar="S")
    seed: int | None = option(None, "random seed of OMPL planners", kind=int, minimum=0)
    risk: float = option(0.0, "κ: plan on mean + κ·σ (needs the costmap's σ: an ensemble model)", kind=float,
                         minimum=0, metavar="KAPPA")
    p_max: float | None = option(None, "chance constraint: block every cell (heading bin) whose P(stuck) exceeds P "
                                       "(needs the costmap's p_stuck layer)", kind=float, minimum=0, maximum=1,
                                 metavar="P")
    failure_cost: float = option(0.0, "λ: every cell costs cost + λ·P/(1 − P), the expected cost of failing there "
                                      "(needs the costmap's p_stuck layer; default 0: none)", kind=float, minimum=0,
                                 metavar="LAMBDA")

    def __post_init__(self) -> None:
        if self.connectivity not in (4, 8):
            raise PlanningError(f"connectivity must be 4 or 8, got {self.connectivity!r}")
        if self.time_limit is not None:
            try:
                time_limit = float(self.time_limit)
            except (TypeError, ValueError):
                raise PlanningError(f"time_limit must be a number of seconds, got {self.time_limit!r}") from None
            if not (0 < time_limit < math.inf):
                raise PlanningError(f"time_limit must be positive and finite, got {time_limit}")
            object.__setattr__(self, "time_limit", time_limit)
        if self.seed is not None:
            try:
                seed = operator.index(self.seed)
            except TypeError:
                raise PlanningError(f"seed must be a non-negative integer, got {self.seed!r}") from None
            if seed < 0:
                raise PlanningError(f"seed must be a non-negative integer, got {seed}")
            object.__setattr__(self, "seed", seed)
        object.__setattr__(self, "corner_cutting", bool(self.corner_cutting))

    @property
    def needs_p_stuck(self) -> bool:
        """Whether a plan with these options reads the costmap's ``p_stuck`` layer to act on it."""
        return self.p_max is not None or bool(self.failure_cost)


@functools.cache  # read for every request the service plans
def option_specs() -> tuple[OptionSpec, ...]:
    """Every :class:`PlanOptions` field's :class:`OptionSpec`, in field order."""
    return tuple(OptionSpec(name=f.name, default=f.default, **f.metadata["spec"]) for f in fields(PlanOptions))
