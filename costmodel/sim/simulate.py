"""Simulated roll-outs: a robot driven over a terrain, what it observed, what it felt, the costs."""

from __future__ import annotations

from collections.abc import Iterator, Sequence

import numpy as np

from costmodel.core.costs import C_MAX, compute_costs
from costmodel.core.errors import TerrexError
from costmodel.core.robots import DEFAULT_RESOLUTION, get_robot
from costmodel.core.run import POSE_RATE_HZ, Run
from costmodel.core.traversability import TRAVERSABLE
from costmodel.sim.bodies import get_body
from costmodel.sim.physics import body_pose, foot_contacts, terrain_response
from costmodel.sim.seeds import check_seed, derived_seed, stream
from costmodel.sim.sensors import observe_map, proprioception
from costmodel.sim.terrain import SimTerrain, check_areas, check_size, generate_terrain
from costmodel.sim.trajectory import drive

DEFAULT_DURATION_S = 90.0
AREA_SHARE = 0.1   # an area listed in Run.area holds at least this share of the poses


def _area_label(terrain: SimTerrain, x: np.ndarray, y: np.ndarray) -> str:
    """The areas driven through, dominant first, as a comma list."""
    ids = terrain.areas_at(*terrain.map.world_to_cell(x, y))
    counts = np.bincount(ids, minlength=len(terrain.area_names))
    order = np.argsort(-counts, kind="stable")
    names = [terrain.area_names[i] for i in order if counts[i] >= AREA_SHARE * ids.size]
    return ",".join(names or [terrain.area_names[order[0]]])


def simulate_run(terrain: SimTerrain, robot: str, seed: int, *,
                 duration_s: float = DEFAULT_DURATION_S) -> Run:
    """Drive ``robot`` (scarab2 or spot) over ``terrain`` for ``duration_s`` at the pose rate.

    The run holds the map the robot's sensors observed (its channels, with sensor noise),
    the noisy trajectory with foot positions, and every cost method of the robot and the traversability label computed from
    those signals (``costmodel.core.costs.compute_costs``, adjusted by Eq. 9). Same inputs → identical
    arrays.
    """
    seed = check_seed(seed)
    body = get_body(robot)
    if not (np.isfinite(duration_s) and 1.0 <= duration_s <= 3600.0):
        raise TerrexError(f"duration must be between 1 and 3600 s, got {duration_s}")
    profile = get_robot(robot)
    response = terrain_response(terrain, body)
    path = drive(terrain, response, seed, duration_s)
    feet, stance = foot_contacts(terrain, body, path.x, path.y, path.yaw, path.commanded_m)
    z, roll, pitch = body_pose(body, feet, stance, path.x, path.y, path.yaw, 1.0 / POSE_RATE_HZ)
    trajectory = proprioception(robot, path.t, path.v_cmd, path.x, path.y, z, roll, pitch, path.yaw, feet,
                                stream(seed, "run", robot, "proprioception"))
    observed = observe_map(terrain, robot, path.x, path.y, stream(seed, "run", robot, "exteroception"))
    return Run(robot=robot, area=_area_label(terrain, path.x, path.y),
               source=f"sim:seed={seed};terrain_seed={terrain.seed};areas={','.join(terrain.areas)};"
                      f"size_m={terrain.size_m:g}",
               map=observed, trajectory=trajectory,
               costs=compute_costs(trajectory, (*profile.cost_methods, TRAVERSABLE), C_MAX, robot), c_max=C_MAX)


def iter_runs(robot: str, n_runs: int, seed: int, *, areas: Sequence[str] | None = None,
              size_m: float = 20.0) -> Iterator[Run]:
    """Roll-outs one at a time, each on its own terrain (see :func:`simulate_runs`).

    The arguments are checked at once (a clear error before any run), the runs made lazily.
    """
    rollouts = iter_rollouts(robot, n_runs, seed, areas=areas, size_m=size_m)
    return (run for _, run in rollouts)


def iter_rollouts(robot: str, n_runs: int, seed: int, *, areas: Sequence[str] | None = None,
                  size_m: float = 20.0) -> Iterator[tuple[SimTerrain, Run]]:
    """:func:`iter_runs` with the terrain of each run: ``(terrain, run)`` pairs."""
    seed = check_seed(seed)
    get_body(robot)
    allowed = check_areas(areas)
    if isinstance(n_runs, bool) or not isinstance(n_runs, (int, np.integer)) or n_runs < 1:
        raise TerrexError(f"the number of runs must be a positive integer, got {n_runs!r}")
    check_size(size_m, DEFAULT_RESOLUTION)

    def runs() -> Iterator[Run]:
        for i in range(int(n_runs)):
            run_seed = derived_seed(seed, "runs", i)
            terrain = generate_terrain(run_seed, areas=allowed, size_m=size_m)
            yield terrain, simulate_run(terrain, robot, run_seed)
    return runs()


def simulate_runs(robot: str, n_runs: int, seed: int, *, areas: Sequence[str] | None = None,
                  size_m: float = 20.0) -> list[Run]:
    """``n_runs`` roll-outs of ``robot``, run i on a fresh terrain of seed ``derived(seed, i)``.

    Deterministic for a seed; two seeds share no terrain, so runs of different seeds can serve
    as training and test sets. Both robots with the same seed drive the same terrains. Each
    run's ``source`` names its seed, terrain seed, areas and size, which reproduce it.
    """
    return list(iter_runs(robot, n_runs, seed, areas=areas, size_m=size_m))
