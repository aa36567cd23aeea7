"""Simulated terrain and robots: the data source Terrex learns from (SPEC §4, docs/simulator.md).

``generate_terrain`` builds a procedural world of areas (hall, room, chiffon, stones, grass,
slope, steps) with hidden properties; ``simulate_run`` drives scarab2 or spot over it and
returns a :class:`costmodel.core.run.Run` with the robot's observed map and its costs;
``truth_fields`` gives the expected measured cost of every cell and heading (the ground truth
the measured costs sample), ``stuck_mask`` where the robot makes no headway.
"""

from costmodel.sim.areas import AREA_NAMES
from costmodel.sim.bodies import BODIES, SIMULATED_ROBOTS, Body, get_body
from costmodel.sim.simulate import iter_rollouts, iter_runs, simulate_run, simulate_runs
from costmodel.sim.terrain import SimTerrain, generate_terrain
from costmodel.sim.truth import Truth, floor_rmse, pose_values, stuck_mask, truth_fields

__all__ = ["AREA_NAMES", "BODIES", "SIMULATED_ROBOTS", "Body", "SimTerrain", "Truth", "floor_rmse",
           "generate_terrain", "get_body", "iter_rollouts", "iter_runs", "pose_values", "simulate_run",
           "simulate_runs", "stuck_mask", "truth_fields"]
