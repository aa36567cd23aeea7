"""Scenarios: the runs each role gets, drawn at random per scenario as the thesis did."""

from __future__ import annotations

import zlib
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from costmodel.core.errors import TerrexError
from costmodel.experiments.protocols import Protocol


@dataclass(frozen=True)
class Scenario:
    """Scenario ``index`` of a protocol: run files per role."""

    index: int
    runs: dict[str, list[Path]]


def terrain_of_file(path: Path) -> str:
    """The terrain a pool's run file drove on, from its name: the heightmap of a public
    Pioneer run (``<heightmap>_training_<n>.h5``); a simulated pool run has its own."""
    return Path(path).stem.split("_training_")[0]


def draw_scenarios(protocol: Protocol, pools: dict[str, list[Path]]) -> list[Scenario]:
    """``protocol.scenarios`` scenarios. In each, every pool is shuffled with a generator
    seeded by ``(protocol.scenario_seed, index)`` and the roles drawing from it take the next
    runs in that order, in the order of ``protocol.draws`` (consecutive slices), so the roles
    of one pool never share a run (the thesis first set the test runs aside, then drew
    teacher and student runs from the rest); a draw that ``avoid``s a role skips the runs on
    that role's terrains (:func:`terrain_of_file`)."""
    needed: dict[str, int] = {}
    for draw in protocol.draws:
        needed[draw.pool] = needed.get(draw.pool, 0) + draw.count
    for pool, count in needed.items():
        if len(pools[pool]) < count:
            raise TerrexError(f"pool {pool} has {len(pools[pool])} runs, a scenario of {protocol.name} needs {count}")
    scenarios = []
    for index in range(protocol.scenarios):
        rng = np.random.default_rng([zlib.crc32(protocol.scenario_seed.encode()), index])
        order = {pool: rng.permutation(len(paths)).tolist() for pool, paths in sorted(pools.items())}
        taken: dict[str, set[int]] = {pool: set() for pool in pools}
        runs: dict[str, list[Path]] = {}
        for draw in protocol.draws:
            avoided = {terrain_of_file(path) for path in runs.get(draw.avoid, [])}
            free = [i for i in order[draw.pool] if i not in taken[draw.pool]
                    and terrain_of_file(pools[draw.pool][i]) not in avoided]
            if len(free) < draw.count:
                raise TerrexError(f"pool {draw.pool} has {len(free)} runs off the {draw.avoid} runs' terrains, "
                                  f"{protocol.name} needs {draw.count}")
            runs[draw.role] = [pools[draw.pool][i] for i in free[:draw.count]]
            taken[draw.pool].update(free[:draw.count])
        scenarios.append(Scenario(index, runs))
    return scenarios
