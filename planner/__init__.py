"""Terrex planner: exact grid Dijkstra/A* (SPEC Eq. 2) and OMPL planners on costmaps, behind one
interface in a registry (:mod:`planner.methods`; pick one by name with :func:`plan`'s ``method``).

Arrays in, paths out — the planner knows costmaps, not cost models or terrain maps. The search
(numba-compiled) is imported on first use, so that :class:`GridGeometry` (the map convention
``costmodel`` shares, :mod:`planner.geometry`) and :class:`PlanningError` come without it.
"""

from importlib import import_module

from planner.errors import PlanningError
from planner.geometry import GridGeometry

# name -> module that defines it, imported on first use (most load the numba search code)
_LAZY = {
    "CostToGo": "planner.fields",
    "FieldCache": "planner.fields",
    "costmap_digest": "planner.fields",
    "plan_to_goal": "planner.fields",
    "PlanOptions": "planner.options",
    "PlannedPath": "planner.path",
    "PlannerMethod": "planner.methods",
    "get_method": "planner.methods",
    "method_names": "planner.methods",
    "path_cost": "planner.objectives",
    "plan": "planner.planning",
    "warm_up": "planner.planning",
    "WorldPath": "planner.world",
    "plan_world": "planner.world",
}


def __getattr__(name: str):
    if name in _LAZY:
        value = getattr(import_module(_LAZY[name]), name)
        globals()[name] = value  # later reads find it here, not through this hook (~2 µs a call)
        return value
    raise AttributeError(f"module 'planner' has no attribute {name!r}")


__all__ = ["CostToGo", "FieldCache", "GridGeometry", "PlanOptions", "PlannedPath", "PlannerMethod", "PlanningError",
           "WorldPath", "costmap_digest", "get_method", "method_names", "path_cost", "plan", "plan_to_goal",
           "plan_world", "warm_up"]
