"""The planner methods behind one interface, found by name (as nav2's planner server holds its
plugins).

A method is an object with the :class:`PlannerMethod` attributes and ``search``. Each module of
this package lists its methods in a module-level ``METHODS`` tuple; the registry imports every
module here on first use, so a new method is one file in ``planner/methods/`` (its heavy
dependencies, e.g. OMPL, imported inside ``search``, not at module import).

:func:`planner.plan` validates the costmap, start and goal, picks the objective (the method's
``default_objective`` when none is asked) and calls ``get_method(name).search(...)``.
"""

from __future__ import annotations

import functools
import importlib
import pkgutil
from dataclasses import dataclass
from typing import Protocol, runtime_checkable

from planner.errors import PlanningError
from planner.grid import Grid
from planner.objectives import Objective
from planner.path import PlannedPath


@dataclass(frozen=True)
class SearchOptions:
    """What a method's search takes of the plan's options (:class:`planner.options.PlanOptions`),
    already checked.

    ``connectivity`` 4 or 8 and ``corner_cutting`` apply to grid moves; ``time_limit`` seconds
    (None: the method's own default, none for the grid methods); ``seed`` a non-negative int or
    None (only randomised methods use it)."""

    connectivity: int = 8
    corner_cutting: bool = True
    time_limit: float | None = None
    seed: int | None = None


@runtime_checkable
class PlannerMethod(Protocol):
    """One planning method.

    ``name`` is what a request names it by (``"astar"``, ``"ompl:bitstar"``);
    ``default_objective`` the objective used when none is asked; ``oriented`` whether it plans on
    an oriented ``[K, H, W]`` costmap; ``continuous`` whether its path is a polyline in the plane
    (an anytime search that runs for its whole time limit) rather than a chain of grid cells.
    """

    name: str
    default_objective: str
    oriented: bool
    continuous: bool

    def search(self, grid: Grid, start: tuple[int, int], goal: tuple[int, int],
               objective: Objective, options: SearchOptions) -> PlannedPath:
        """The best path found from ``start`` to ``goal`` (in-map, unblocked cells of ``grid``)
        under ``objective``; ``found=False`` when there is none or the time ran out."""
        ...


@functools.cache
def _registry() -> dict[str, PlannerMethod]:
    methods: dict[str, PlannerMethod] = {}
    for module_info in sorted(pkgutil.iter_modules(__path__), key=lambda info: info.name):
        module = importlib.import_module(f"{__name__}.{module_info.name}")
        for method in getattr(module, "METHODS", ()):
            if method.name in methods:
                raise RuntimeError(f"planner method {method.name!r} is defined twice "
                                   f"(second time in {module.__name__})")
            methods[method.name] = method
    return methods


def method_names() -> tuple[str, ...]:
    """Every registered method's name: the grid methods first, then the rest in name order."""
    methods = _registry()
    return tuple(sorted(methods, key=lambda name: (methods[name].continuous, name)))


def oriented_method_names() -> tuple[str, ...]:
    """The methods that plan on a costmap's heading bins (``oriented``), in :func:`method_names` order."""
    return tuple(name for name in method_names() if _registry()[name].oriented)


def get_method(name: str) -> PlannerMethod:
    """The method called ``name``; :class:`PlanningError` naming the choices when none is."""
    methods = _registry()
    if isinstance(name, str) and name in methods:
        return methods[name]
    family, _, member = name.partition(":") if isinstance(name, str) else ("", "", "")
    kin = [known for known in method_names() if member and known.startswith(f"{family}:")]
    if kin:  # "ompl:prm": name the family's members
        raise PlanningError(f"unknown {family.upper()} planner {member!r}; choose one of {', '.join(kin)}")
    raise PlanningError(f"unknown method {name!r}; choose one of {', '.join(method_names())}")
