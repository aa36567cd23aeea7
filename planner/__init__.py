"""Terrex planner: exact grid Dijkstra/A* (SPEC Eq. 2) and OMPL planners on costmaps, behind one
interface in a registry (:mod:`planner.methods`; pick one by name with :func:`plan`'s ``method``).

Arrays in, paths out — the planner knows costmaps, not cost models or terrain maps.
"""

from planner.errors import PlanningError
from planner.methods import PlannerMethod, get_method, method_names
from planner.objectives import path_cost
from planner.path import GridGeometry, PlannedPath
from planner.planning import plan, warm_up
from planner.world import WorldPath, plan_world

__all__ = ["GridGeometry", "PlannedPath", "PlannerMethod", "PlanningError", "WorldPath", "get_method",
           "method_names", "path_cost", "plan", "plan_world", "warm_up"]
