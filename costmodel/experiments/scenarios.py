"""Scenarios: the runs each role gets, drawn at random per scenario as the thesis did."""

from __future__ import annotations

import zlib
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from costmodel.errors import TerrexError
from costmodel.experiments.protocols import Protocol


@dataclass(frozen=True)
class Scenario:
    """Scenario ``index`` of a protocol: run files per role."""

    index: int
    runs: dict[str, list[Path]]


def draw_scenarios(protocol: Protocol, pools: dict[str, list[Path]]) -> list[Scenario]:
    """``protocol.scenarios`` scenarios. In each, every pool is shuffled with a generator
    seeded by ``(protocol.scenario_seed, index)`` and the roles drawing from it take
    consecutive slices in the order of ``protocol.draws``, so the roles of one pool never
    share a run (the thesis first set the test runs aside, then drew teacher and student
    runs from the rest)."""
    needed: dict[str, int] = {}
    for draw in protocol.draws:
        needed[draw.pool] = needed.get(draw.pool, 0) + draw.count
    for pool, count in needed.items():
        if len(pools[pool]) < count:
            raise TerrexError(f"pool {pool} has {len(pools[pool])} runs, a scenario of {protocol.name} needs {count}")
    scenarios = []
    for index in range(protocol.scenarios):
        rng = np.random.default_rng([zlib.crc32(protocol.scenario_seed.encode()), index])
        order = {pool: rng.permutation(len(paths)) for pool, paths in sorted(pools.items())}
        taken = {pool: 0 for pool in pools}
        runs: dict[str, list[Path]] = {}
        for draw in protocol.draws:
            start = taken[draw.pool]
            runs[draw.role] = [pools[draw.pool][i] for i in order[draw.pool][start:start + draw.count]]
            taken[draw.pool] = start + draw.count
        scenarios.append(Scenario(index, runs))
    return scenarios
