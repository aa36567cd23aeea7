"""Terrex cost-model core: maps, run files, cost methods, simulator, CNN, costmaps, transfer.

No web code here; the service in `app` adapts this package. The learned-model API
(`load_model`, `CostModel`, `train`, `evaluate`, `transfer`) and the one scoring call (`score`,
`ScoredCostmap`) are imported on first use, so that reading maps and run files does not pay for
importing torch.
"""

from importlib import import_module

from costmodel.core.errors import FormatError, MapError, ModelError, TerrexError
from costmodel.io.h5files import read_map, read_run, write_map, write_run
from costmodel.core.robots import ROBOTS, RobotProfile, get_robot
from costmodel.core.run import COST_METHODS, POSE_RATE_HZ, Run, Trajectory
from costmodel.core.terrain_map import TerrainMap

# name -> module that defines it (torch-backed, imported lazily)
_LAZY = {
    "CostModel": "costmodel.model.cost_model",
    "load_model": "costmodel.model.loading",
    "train": "costmodel.learn.training",
    "evaluate": "costmodel.learn.evaluation",
    "transfer": "costmodel.learn.transfer",
    "score": "costmodel.model.costmaps",
    "ScoredCostmap": "costmodel.model.costmaps",
}


def __getattr__(name: str):
    if name in _LAZY:
        return getattr(import_module(_LAZY[name]), name)
    raise AttributeError(f"module 'costmodel' has no attribute {name!r}")


__all__ = [
    "COST_METHODS", "POSE_RATE_HZ", "ROBOTS", "CostModel", "FormatError", "MapError",
    "ModelError", "RobotProfile", "Run", "ScoredCostmap", "TerrainMap", "TerrexError", "Trajectory", "evaluate",
    "get_robot", "load_model", "read_map", "read_run", "score", "train", "transfer", "write_map", "write_run",
]
