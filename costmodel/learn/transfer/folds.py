"""Cross-fitting folds of the student's runs for the automatic choice.

Fold 0 is the split every candidate is trained on and returned from
(:func:`~costmodel.learn.transfer.split.student_split`); folds 1.. hold out *other*
terrains of the same size (the next slices of the same seeded order of the runs' terrains;
for a single run, the chunks before its last), so every fold trains on as much data as the
returned model. The choice pools the validation errors of all folds: it sees as many
held-out terrains as there are folds, not one, and the models it compares are trained on the
amount of data the returned one is.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from costmodel.core.run import Run
from costmodel.learn.splits import terrain_of
from costmodel.learn.transfer.split import chunk_run, student_split

DEFAULT_FOLDS = 3


def fold_count(terrains: Sequence[str], val_fraction: float, folds: int = DEFAULT_FOLDS) -> int:
    """How many folds :func:`fold_splits` makes of runs on ``terrains`` (one name per run):
    1 without validation; for one run, up to its ``round(1/val_fraction)`` chunks; else as
    many disjoint held-out sets of ``costmodel.learn.splits.validation_split``'s size as the
    runs' terrains (their runs, when all share one) hold."""
    if len(terrains) == 1:
        return min(folds, max(2, round(1.0 / val_fraction))) if val_fraction > 0 else 1
    groups = len(set(terrains)) if len(set(terrains)) >= 2 else len(terrains)
    if val_fraction == 0 or groups < 2:
        return 1
    n_val = min(groups - 1, max(1, round(val_fraction * groups)))
    return max(1, min(folds, groups // n_val))


def fold_splits(runs: Sequence[Run], val_fraction: float, seed: int,
                folds: int = DEFAULT_FOLDS) -> list[tuple[list[Run], list[Run], str]]:
    """Up to ``folds`` ``(fit runs, validation runs, how)``, fold 0 being
    :func:`student_split`'s; fewer when the runs do not hold ``folds`` disjoint validation
    sets of its size (none beyond fold 0 without validation)."""
    runs = list(runs)
    first = student_split(runs, val_fraction, seed)
    if not first[1]:
        return [first]
    if len(runs) == 1:
        pieces = chunk_run(runs[0], max(2, round(1.0 / val_fraction)))
        found = []
        for j in range(min(folds, len(pieces))):
            held = len(pieces) - 1 - j
            found.append(([p for i, p in enumerate(pieces) if i != held], [pieces[held]],
                          f"chunk {held + 1} of {len(pieces)} of the one run"))
        return found
    # the grouping and order of costmodel.learn.splits.validation_split, sliced further
    terrains = list(dict.fromkeys(terrain_of(run) for run in runs))
    keys = [terrain_of(run) for run in runs] if len(terrains) >= 2 else list(range(len(runs)))
    groups = list(dict.fromkeys(keys))
    order = np.random.default_rng(seed).permutation(len(groups)).tolist()
    held_first = {id(run) for run in first[1]}
    n_val = len({key for run, key in zip(runs, keys) if id(run) in held_first})
    found = [first]
    for j in range(1, fold_count(keys, val_fraction, folds)):
        held = {groups[i] for i in order[j * n_val:(j + 1) * n_val]}
        found.append(([run for run, key in zip(runs, keys) if key not in held],
                      [run for run, key in zip(runs, keys) if key in held],
                      f"{n_val} of {len(groups)} {'terrains' if len(terrains) >= 2 else 'runs'}, fold {j}"))
    return found
