"""The benches' untrained cost models and terrains of bench/costmap.py and bench/dense_ab.py (the
figures' FLOPs credited as :meth:`DenseScorer.flops_per_position` counts them)."""

from __future__ import annotations

import time

from costmodel.core.terrain_map import TerrainMap
from costmodel.learn.recipe import ARCHITECTURE_IDS, DEFAULT_ARCHITECTURES
from costmodel.model.cost_model import CostModel
from costmodel.model.dense import DenseScorer

from bench.untrained import untrained_model

# after a multi-threaded matmul its OpenMP team spins on for a while: 4-7 CPU ms within ~20 ms
# (loaded 2-core VM, per-thread schedstat), 6-7 ms of it inside a 512² costmap timed right after
MATMUL_SETTLE_S = 0.1
# the two map-frame models the dense keys are named after: (robot, channels, window)
ROBOTS = {"w8": ("scarab2", ["elevation", "a", "b"], 8), "w16": ("spot", ["elevation"], 16)}


def robot_default_architecture(robot: str, cost: str) -> str:
    """What ``costmodel.train`` builds for ``robot``'s ``cost`` (``DEFAULT_ARCHITECTURES``)."""
    return DEFAULT_ARCHITECTURES.get((robot, cost), ARCHITECTURE_IDS[0])


def bench_model(key: str, frame: str = "map", ahead: int = 0, headings: int | None = None) -> CostModel:
    robot, channels, window = ROBOTS[key]
    return untrained_model(robot, channels, window, frame, ahead, headings)


def costmap_flops(model: CostModel, cells: int) -> float:
    """FLOPs of ``model``'s whole-map costmap of a ``cells``² map (one window per interior cell,
    as ``DenseScorer.flops_per_position`` credits a window)."""
    return DenseScorer(model.network, model.window).flops_per_position() * (cells - model.window + 1) ** 2



def settle_after_matmul() -> None:
    """Wait out the matmul baseline's spinning OpenMP threads (:data:`MATMUL_SETTLE_S`) before
    timing a costmap, so that its clock does not carry the baseline's threads."""
    time.sleep(MATMUL_SETTLE_S)


def terrain(cells: int) -> TerrainMap:
    from costmodel.sim import generate_terrain

    return generate_terrain(0, size_m=cells * 0.075).map

