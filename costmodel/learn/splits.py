"""The runs a training takes: the terrain each run drove on, validation runs held out by
terrain, and the checks that runs fit together (one robot, one grid, one ``c_max``)."""

from __future__ import annotations

import hashlib
import re
from collections.abc import Sequence

import numpy as np

from costmodel.core.errors import TerrexError
from costmodel.core.resample import same_grid
from costmodel.core.run import Run


def terrain_of(run: Run) -> str:
    """The terrain a run drove on, as a name: ``sim:<terrain seed>`` for simulated runs,
    ``chavez2018:<heightmap>`` for the public Pioneer runs, else ``map:<digest>`` of the map's
    grid and layers (runs on one map share a terrain)."""
    match = re.search(r"(?:^|;)terrain_seed=(\d+)", run.source) if run.source.startswith("sim:") else None
    if match:
        return f"sim:{match[1]}"
    if run.source.startswith("chavez2018/"):
        return f"chavez2018:{run.area}"
    digest = hashlib.sha256(np.array([run.map.resolution, run.map.origin_x, run.map.origin_y], "<f8").tobytes())
    for name in sorted(run.map.layers):
        digest.update(name.encode() + b"\0" + np.ascontiguousarray(run.map.layers[name], "<f4").tobytes())
    return f"map:{digest.hexdigest()[:16]}"


def validation_split(runs: Sequence[Run], val_fraction: float, seed: int,
                     matched: str | None = None) -> tuple[list[Run], list[Run], str]:
    """``(training runs, validation runs, how)``: ``round(val_fraction · n)`` of the runs'
    ``n`` terrains (:func:`terrain_of`) held out whole, drawn with ``seed`` (at least one when
    the fraction is positive and there are two terrains or more), so validation measures the
    model on terrain it did not train on. Runs of a single terrain are split by run instead
    (``how`` says which).

    ``matched`` (a cost method the runs carry, e.g. the training target): of
    :data:`MATCHED_DRAWS` draws with ``seed`` (the first the unmatched draw), the one whose
    validation poses' mean of that cost is closest to all the runs' (ties: the earlier draw), so
    a validation set drawn from terrains of very different rates (the Pioneer's heightmaps are
    12–61 % not traversable) carries about the rate of the whole."""
    if not 0.0 <= val_fraction < 1.0:
        raise TerrexError(f"validation fraction must be in [0, 1), got {val_fraction}")
    terrains = list(dict.fromkeys(terrain_of(run) for run in runs))
    keys = [terrain_of(run) for run in runs] if len(terrains) >= 2 else list(range(len(runs)))
    groups = list(dict.fromkeys(keys))
    n_val = 0 if val_fraction == 0 or len(groups) < 2 else min(len(groups) - 1, max(1, round(val_fraction * len(groups))))
    rng = np.random.default_rng(seed)
    draws = [rng.permutation(len(groups))[:n_val] for _ in range(MATCHED_DRAWS if matched and n_val else 1)]
    chosen = _closest_draw(runs, keys, groups, draws, matched) if matched and n_val else draws[0]
    held = {groups[i] for i in chosen.tolist()}
    how = (f"{n_val} of {len(groups)} terrains" if len(terrains) >= 2 else f"{n_val} of {len(groups)} runs of one terrain")
    if matched and n_val:
        how += f", matched on the mean {matched}"
    return ([run for run, key in zip(runs, keys) if key not in held],
            [run for run, key in zip(runs, keys) if key in held], how)


MATCHED_DRAWS = 16   # validation_split's draws to match on; few enough that seeds still draw different sets


def _closest_draw(runs: Sequence[Run], keys: list, groups: list, draws: list[np.ndarray], cost: str) -> np.ndarray:
    """The draw of ``draws`` (indices into ``groups``) whose runs' mean ``cost`` over their
    finite poses is closest to all runs' (ties: the first)."""
    totals = np.zeros((len(groups), 2))   # per group: the sum of the cost, the poses
    for run, key in zip(runs, keys):
        values = np.asarray(run.cost(cost), dtype=np.float64)
        values = values[np.isfinite(values)]
        totals[groups.index(key)] += (values.sum(), values.size)
    overall = totals[:, 0].sum() / max(totals[:, 1].sum(), 1.0)
    gaps = [abs(totals[d, 0].sum() / max(totals[d, 1].sum(), 1.0) - overall) for d in draws]
    return draws[int(np.argmin(gaps))]


def matched_on(val_split: str, cost: str) -> str | None:
    """The cost a ``val_split`` recipe option (``costmodel.learn.recipe.VAL_SPLITS``) matches the
    validation terrains on: ``cost`` (the training target) for ``"matched"``, None for ``"random"``."""
    from costmodel.learn.recipe import VAL_SPLITS

    if val_split not in VAL_SPLITS:
        raise TerrexError(f"unknown validation split {val_split!r} (known: {', '.join(VAL_SPLITS)})")
    return cost if val_split == "matched" else None


def split_runs(runs: Sequence[Run], val_fraction: float, seed: int,
               matched: str | None = None) -> tuple[list[Run], list[Run]]:
    """:func:`validation_split` without its description: whole terrains held out (whole runs
    when all runs share one terrain), ``round(val_fraction · n)`` of them, drawn with ``seed``
    (``matched``: on that cost's mean)."""
    train_runs, val_runs, _ = validation_split(runs, val_fraction, seed, matched)
    return train_runs, val_runs


def check_runs(runs: Sequence[Run], robot: str, role: str) -> float:
    """The runs' common map resolution; clear errors for another robot or mixed grids."""
    resolutions = []
    for index, run in enumerate(runs):
        if run.robot != robot:
            raise TerrexError(f"{role} run {index} ({run.source}) is a {run.robot!r} run, not {robot!r}")
        resolutions.append(run.map.resolution)
    if not same_grid(max(resolutions), min(resolutions)):
        raise TerrexError(f"{role} runs mix map resolutions {sorted(set(resolutions))} m; resample them to one grid")
    return resolutions[0]


def common_c_max(runs: Sequence[Run]) -> float:
    """The ``c_max`` (Eq. 9) all runs' costs were adjusted with; the model's output ceiling."""
    values = sorted({float(run.c_max) for run in runs})
    if len(values) != 1:
        raise TerrexError(f"runs were adjusted with different c_max values {values}; train on runs of one c_max")
    return values[0]
