"""Terrex cost-model core: maps, run files, cost methods, simulator, CNN, costmaps, transfer.

No web code here; the service in `app` adapts this package.
"""

from costmodel.errors import FormatError, MapError, ModelError, TerrexError
from costmodel.h5files import read_map, read_run, write_map, write_run
from costmodel.robots import ROBOTS, RobotProfile, get_robot
from costmodel.run import COST_METHODS, Run, Trajectory
from costmodel.terrain_map import TerrainMap

__all__ = [
    "COST_METHODS", "ROBOTS", "FormatError", "MapError", "ModelError", "RobotProfile", "Run",
    "TerrainMap", "TerrexError", "Trajectory", "get_robot", "read_map", "read_run",
    "write_map", "write_run",
]
