"""Pools of runs the experiments draw from, cached on disk as run files.

A simulated pool is ``n`` roll-outs of one robot, run ``i`` on its own terrain of seed
``derived_seed(seed, "pool", i)`` restricted to ``areas_per_run`` areas drawn at random (a
data-collection run covers a part of a site, as each of the thesis's cave datasets covered
one part of the cave, not the whole catalogue of terrains). Pools live in
``CACHE/pools/<robot>-seed<S>-n<N>-a<A>-<code>/run_XXX.h5``, where ``<code>`` is a digest of the
simulator's and cost methods' source: when the physics changes, the pool is simulated again
instead of silently mixing old and new runs. The Pioneer pool is the public runs imported once
into ``CACHE/pools/pioneer3at-chavez2018-<code>/``.
"""

from __future__ import annotations

import hashlib
import os
from collections.abc import Collection, Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from costmodel.core.errors import TerrexError
from costmodel.core.run import Run
from costmodel.io.h5files import read_run, write_run
from costmodel.learn.provenance import PACKAGE, source_digest

DEFAULT_CACHE = Path(os.environ.get("XDG_CACHE_HOME", Path.home() / ".cache")) / "terrex" / "experiments"


def simulator_digest() -> str:
    """Digest of the code that makes a simulated run: ``costmodel/sim`` and the cost methods."""
    return source_digest(list((PACKAGE / "sim").glob("*.py")) + [PACKAGE / "core/costs.py", PACKAGE / "core/run.py",
                                                                PACKAGE / "core/traversability.py"])


def pioneer_digest() -> str:
    """Digest of the code that imports the public Pioneer runs."""
    return source_digest([PACKAGE / "datasets/pioneer.py", PACKAGE / "datasets/pioneer_labels.py",
                          PACKAGE / "core/costs.py", PACKAGE / "core/traversability.py",
                          PACKAGE / "io/importers/binning.py"])


@dataclass(frozen=True)
class PoolSpec:
    """A pool of simulated runs (see the module docstring); ``duration_s``/``size_m`` per run.
    ``runs_per_terrain``: consecutive runs share one terrain (each with its own start and
    noise), so a terrain seed is a group of runs (the generalization protocol).
    ``extra_areas``: areas every terrain of the pool has besides its drawn ones (the opt-in
    ``boulders``: terrain where Spot, too, gets stuck)."""

    robot: str
    seed: int
    runs: int
    areas_per_run: int = 2
    duration_s: float = 90.0
    size_m: float = 20.0
    runs_per_terrain: int = 1
    extra_areas: tuple[str, ...] = ()

    def folder(self, cache: Path) -> Path:
        shared = f"-r{self.runs_per_terrain}" if self.runs_per_terrain > 1 else ""
        extra = "".join(f"-x{name}" for name in self.extra_areas)
        return (cache / "pools" / f"{self.robot}-seed{self.seed}-n{self.runs}-a{self.areas_per_run}"
                f"-d{self.duration_s:g}-s{self.size_m:g}{shared}{extra}-{simulator_digest()}")


def run_areas(seed: int, index: int, count: int) -> list[str]:
    """The areas of pool terrain ``index`` (``count`` of the simulator's areas, drawn with the pool's seed)."""
    from costmodel.sim import AREA_NAMES
    from costmodel.sim.seeds import stream

    rng = stream(seed, "pool-areas", index)
    return [AREA_NAMES[i] for i in sorted(rng.choice(len(AREA_NAMES), size=count, replace=False))]


def simulate_pool_run(spec: PoolSpec, index: int) -> Run:
    """Run ``index`` of pool ``spec`` (deterministic): on terrain ``index // runs_per_terrain``
    (with one run per terrain, the run's seed is its terrain's)."""
    from costmodel.sim import generate_terrain, simulate_run
    from costmodel.sim.seeds import derived_seed

    terrain_index = index // spec.runs_per_terrain
    terrain_seed = derived_seed(spec.seed, "pool", terrain_index)
    seed = terrain_seed if spec.runs_per_terrain == 1 else derived_seed(spec.seed, "pool-run", index)
    areas = run_areas(spec.seed, terrain_index, spec.areas_per_run) + list(spec.extra_areas)
    terrain = generate_terrain(terrain_seed, areas=areas, size_m=spec.size_m)
    return simulate_run(terrain, spec.robot, seed, duration_s=spec.duration_s)


def pool_files(spec: PoolSpec, cache: Path) -> list[Path]:
    """The run files of pool ``spec``, simulating the ones not cached yet."""
    folder = spec.folder(cache)
    paths = [folder / f"run_{index:03d}.h5" for index in range(spec.runs)]
    for index, path in enumerate(paths):
        if not path.is_file():
            write_run(path, simulate_pool_run(spec, index))
    return paths


def pioneer_files(data_dir: Path | None, cache: Path, stems: Collection[str] | None = None) -> list[Path]:
    """Run files of the public Pioneer runs in ``data_dir`` (the chavez2018 folder; imported into
    the cache once, keyed by the import code and the heightmaps' heights), sorted by name: every
    run, or those whose file stems are ``stems`` (a reduced protocol's few: only they are
    imported, the quick protocol's 6 of 160). A whole import is marked ``.complete``, a part
    ``.complete-<digest of its stems>``; each run file is written whole or not at all."""
    from costmodel.datasets.pioneer import import_pioneer

    if data_dir is None:
        raise TerrexError("this protocol uses the public Pioneer runs (chavez2018): pass --pioneer-data or --data-dir")
    if not (data_dir / "runs").is_dir():
        raise TerrexError(f"{data_dir}: the public Pioneer runs (chavez2018, with runs/ and heightmaps/) "
                          f"are not there; pass --pioneer-data")
    from costmodel.datasets.pioneer import height_scales

    heights = hashlib.sha256(repr(sorted((k, v["z"]) for k, v in height_scales(data_dir).items())).encode())
    folder = cache / "pools" / f"pioneer3at-chavez2018-{pioneer_digest()}-h{heights.hexdigest()[:8]}"
    whole = folder / ".complete"
    done = whole if stems is None else folder / f".complete-{hashlib.sha256(repr(sorted(stems)).encode()).hexdigest()[:12]}"
    if not (whole.is_file() or done.is_file()):
        for pattern in ["*.csv"] if stems is None else [f"{stem}.csv" for stem in sorted(stems)]:
            import_pioneer(data_dir, folder, pattern=pattern, progress=False)
        done.write_text("imported\n")
    files = sorted(folder.glob("*.h5"))
    return files if stems is None else [path for path in files if path.stem in stems]


def load_runs(paths: Sequence[Path]) -> list[Run]:
    """The runs of ``paths``, in order."""
    return [read_run(path) for path in paths]


def pool_costs(paths: Sequence[Path], method: str) -> np.ndarray:
    """All poses' ``method`` costs of a pool (for describing it)."""
    return np.concatenate([read_run(path).cost(method) for path in paths])
