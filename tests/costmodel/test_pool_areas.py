"""A simulated pool's ``extra_areas``: every terrain of the pool has them besides its drawn
areas (the opt-in boulder field), and the pool is cached apart from the one without."""

from __future__ import annotations

from pathlib import Path

import pytest

from costmodel.experiments.pools import PoolSpec, run_areas, simulate_pool_run


@pytest.mark.slow  # four short simulated runs
def test_extra_areas_join_every_terrain_of_a_pool():
    plain = PoolSpec("spot", seed=5, runs=2, duration_s=4.0, size_m=6.0)
    boulders = PoolSpec("spot", seed=5, runs=2, duration_s=4.0, size_m=6.0, extra_areas=("boulders",))
    for index in range(2):
        drawn = run_areas(5, index, plain.areas_per_run)
        assert "boulders" not in drawn
        assert f"areas={','.join(drawn)};" in simulate_pool_run(plain, index).source
        assert f"areas={','.join([*drawn, 'boulders'])};" in simulate_pool_run(boulders, index).source
    cache = Path("cache")
    assert boulders.folder(cache) != plain.folder(cache) and "-xboulders-" in boulders.folder(cache).name
