"""Terrex planner: exact grid Dijkstra/A* (SPEC Eq. 2) and OMPL planners on costmaps.

Arrays in, paths out — the planner knows costmaps, not cost models or terrain maps.
"""

from planner.errors import PlanningError
from planner.objectives import path_cost
from planner.path import GridGeometry, Path
from planner.planning import plan, warm_up
from planner.world import WorldPath, plan_world

__all__ = ["GridGeometry", "Path", "PlanningError", "WorldPath", "path_cost", "plan", "plan_world", "warm_up"]
