"""Running the generalization protocol (``costmodel.experiments.generalization``): its run pools,
the inner trainings, the choices, the members, and the report."""

from __future__ import annotations

import os
import time
from pathlib import Path

from costmodel.core.run import Run
from costmodel.experiments.generalization import Dataset, Sizes, choose, member_tasks, plan_folds, sizes
from costmodel.experiments.generalization_report import aggregate, write_outputs
from costmodel.experiments.pools import DEFAULT_CACHE, load_runs, pioneer_files, pool_files
from costmodel.experiments.protocols import preset_flag
from costmodel.experiments.runner import run_tasks
from costmodel.experiments.tasks import RESULT_FILE, Task, model_dir
from costmodel.learn.splits import terrain_of


def dataset_files(dataset: Dataset, size: Sizes, cache: Path, pioneer_data: Path | None) -> list[Path]:
    if dataset.pool is not None:
        return pool_files(dataset.pool, cache)
    return pioneer_files(pioneer_data, cache, size.pioneer_runs)


def run_generalization(out: str | os.PathLike, *, preset: str = "full", workers: int = 2,
                       cache: str | os.PathLike | None = None, pioneer_data: str | os.PathLike | None = None,
                       show_progress: bool | None = None, size: Sizes | None = None) -> dict:
    """Run the protocol (module docstring); write ``out/TABLE.md``, ``out/results.json`` and
    the figures at the sizes of ``preset`` (``full``, ``quick``, ``smoke``:
    :data:`costmodel.experiments.generalization.PRESETS`); return the ``--json`` line's dict. ``pioneer_data``: the chavez2018 folder
    (needed when the protocol's datasets include the public Pioneer runs); ``size``: other
    sizes than the preset's (a part of it)."""
    started = time.perf_counter()
    size = size or sizes(preset)
    out, cache = Path(out), Path(cache) if cache is not None else DEFAULT_CACHE
    out.mkdir(parents=True, exist_ok=True)
    pioneer_data = Path(pioneer_data) if pioneer_data else None
    datasets = {dataset: dataset_files(dataset, size, cache, pioneer_data) for dataset in size.datasets}
    runs: dict[Path, Run] = {path: run for paths in datasets.values() for path, run in zip(paths, load_runs(paths))}
    terrains = {path: terrain_of(run) for path, run in runs.items()}
    folds, inner = plan_folds(datasets, terrains, size, cache)
    cached = sum((model_dir(cache, key) / RESULT_FILE).is_file() for key in inner)
    results = run_tasks({key: _task(key, spec) for key, spec in inner.items()}, cache, workers=workers,
                        desc="generalization: inner trainings", show=show_progress)
    for fold in folds:
        measured = {str(path.relative_to(cache)): run.cost(fold.cost) for path, run in runs.items()
                    if run.robot == fold.dataset.robot}
        choose(fold, cache, measured)
    members = member_tasks(folds, size)
    cached += sum((model_dir(cache, key) / RESULT_FILE).is_file() for key in members)
    results.update(run_tasks({key: _task(key, spec) for key, spec in members.items()}, cache, workers=workers,
                             desc="generalization: models", show=show_progress))
    found = aggregate(folds, runs, cache, pioneer_data, results)
    seconds = time.perf_counter() - started
    train_seconds = sum(result["seconds"] for result in results.values())
    run_info = {"command": f"terrex experiment generalization{preset_flag(preset)} --workers {workers} "
                           f"--out {out}",
                "wall time": f"{seconds:.0f} s",
                "trainings": f"{len(inner) + len(members)} ({cached} reused from the cache)",
                "training time summed over trainings": f"{train_seconds:.0f} s",
                "pools": ", ".join(f"{d.name}: {len(p)} runs on {len({terrains[x] for x in p})} terrains"
                                   for d, p in datasets.items())}
    return write_outputs(out, found, folds, size, run_info, runs, cache)


def _task(key: str, spec: dict) -> Task:
    return Task(key, spec, (), float(len(spec["runs"]) * spec["epochs"]))
