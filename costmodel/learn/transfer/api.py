"""``costmodel.transfer``: the public entry point of transfer (docs/transfer.md)."""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import replace

from costmodel.core.errors import TerrexError
from costmodel.core.resample import runs_at_resolution
from costmodel.core.robots import RobotProfile, robot_profile
from costmodel.core.run import Run
from costmodel.learn.cards import final_entry
from costmodel.learn.parallel import training_map
from costmodel.learn.training import TrainedModel
from costmodel.learn.transfer.folds import DEFAULT_FOLDS, fold_splits
from costmodel.learn.transfer.selection import choose, with_auto_record
from costmodel.learn.transfer.split import student_split
from costmodel.learn.transfer.variants import (DIRECT, FROZEN_CHOICES, Progress, Student, make_student,
                                                  sample_shortage, train_variant, variant_name)

AUTO = "auto"
CANDIDATES = (DIRECT, *(variant_name(l) for l in FROZEN_CHOICES))


def check_frozen(frozen: int | str) -> int | str:
    """``frozen`` as ``"auto"`` or an int in 0..13; a clear error otherwise."""
    if frozen == AUTO:
        return AUTO
    if isinstance(frozen, str) and frozen.isdigit():
        frozen = int(frozen)
    if isinstance(frozen, bool) or not isinstance(frozen, int) or not 0 <= frozen <= 13:
        raise TerrexError(f"frozen must be 'auto' or a number of layers in 0..13 (the thesis tries 0, 4, 8), "
                          f"got {frozen!r}")
    return frozen


def auto_stages(folds: int = DEFAULT_FOLDS) -> list[str]:
    """The most trainings of ``frozen="auto"`` with ``folds`` folds, in order: the four candidates
    on fold 0, then direct and fold 0's best transfer (``best``) on each further fold — only
    the first four when fold 0's screen stops (:mod:`~costmodel.learn.transfer.selection`)."""
    return ([f"fold0:{name}" for name in CANDIDATES]
            + [f"fold{k}:{name}" for k in range(1, folds) for name in (DIRECT, "best")])


def transfer(teacher: TrainedModel, runs: list[Run], *, robot: str | RobotProfile, cost: str, channels: list[str] | None = None,
             frozen: int | str = AUTO, epochs: int = 300, seed: int = 0, progress: Progress | None = None,
             folds: int = DEFAULT_FOLDS, **options) -> TrainedModel:
    """The teacher's model transferred to ``robot``'s ``runs`` for cost method ``cost``
    (``robot``: a built-in robot's name or a custom robot's profile).

    ``channels``: the student's map layers (default: the robot's); the window is the
    student's (``options["window"]`` or the robot's). Every training uses the recipe of
    ``costmodel.train`` (:data:`costmodel.learn.recipe.DEFAULT_RECIPE`: MSE, AdamW, early stopping
    on held-out runs with best-epoch restore, augmentation, shrinkage toward the constant;
    ``options`` override it), on the fit runs of :func:`~costmodel.learn.transfer.split.student_split`
    (held-out terrain; a held-out stretch of a single run), ``epochs`` at most.
    ``frozen``: layers 1..l stay as the teacher had them (thesis numbering); ``"auto"`` uses
    up to ``folds`` cross-fitting folds (:mod:`~costmodel.learn.transfer.folds`; fold 0 is the
    split above): direct, T0, T4 and T8 on fold 0, then — unless no transfer is 10 % better than
    direct there — direct and fold 0's best transfer on each further fold; it returns that
    transfer as fold 0 trained it only when its RMSE over all folds' held-out runs is 10 % below
    direct's and below it with bootstrap probability ``options["confidence"]`` (default 0.95),
    else fold 0's direct model, its card saying ``"negative_transfer": true``
    (:mod:`costmodel.learn.transfer.selection`). ``progress`` gets one dict per epoch as
    ``costmodel.train``'s, with ``epoch``/``epochs`` counted over every training the call does
    and ``stage`` naming the current one. ``options``: see
    :data:`~costmodel.learn.transfer.variants.TRANSFER_OPTIONS`; ``architecture_id`` is the student's
    (default the teacher's; :func:`~costmodel.learn.transfer.variants.make_student` says which a
    teacher gives).
    """
    if not isinstance(teacher, TrainedModel):
        raise TerrexError(f"transfer takes a trained cost model as its teacher, not {type(teacher).__name__}")
    frozen = check_frozen(frozen)
    profile = robot_profile(robot)
    # student runs at another resolution than the robot's are resampled to it (costmodel.core.resample)
    runs = list(runs_at_resolution(runs, profile.resolution))
    student = make_student(teacher, runs, robot=profile, cost=cost, channels=channels, epochs=epochs, seed=seed,
                           options=options)
    name = student.opts["name"] or f"{profile.name}-{cost}-from-{teacher.name}"
    fit_runs, val_runs, how = student_split(runs, student.opts["val_fraction"], seed)
    if frozen != AUTO:
        stage = variant_name(frozen)
        report = _stage_reporter(progress, [stage], epochs)
        return train_variant(teacher, student, stage, fit_runs, val_runs,
                             (lambda entry: report(stage, entry)) if report else None, name)
    if not val_runs:
        raise TerrexError("frozen='auto' compares the candidates on held-out runs: val_fraction must be above 0")
    if isinstance(folds, bool) or not isinstance(folds, int) or folds < 1:
        raise TerrexError(f"folds must be a positive integer, got {folds!r}")
    splits, skipped = usable_folds(student, fold_splits(runs, student.opts["val_fraction"], seed, folds))
    report = _stage_reporter(progress, auto_stages(len(splits)), epochs)
    (first,) = train_candidates(teacher, student, splits[:1], name, report)
    selection = choose(first, student, splits,
                       lambda best: train_candidates(teacher, student, splits, name, report, (DIRECT, best), 1))
    return with_auto_record(first[selection.choice], replace(selection, skipped_folds=skipped), teacher)


def usable_folds(student: Student, splits: list[tuple[list[Run], list[Run], str]]
                 ) -> tuple[list[tuple[list[Run], list[Run], str]], dict[int, str]]:
    """``(splits kept, why each other was dropped by fold number)``: a further fold (k ≥ 1) whose fit
    runs give the student's window no usable sample (a short run's chunk whose poses all see
    off the map) is left out of the choice rather than stopping it; fold 0 — the returned
    model's — is always kept (its trainings say why they cannot run)."""
    kept, skipped = splits[:1], {}
    for k, split in enumerate(splits[1:], start=1):
        reason = sample_shortage(student, split[0])
        if reason is None:
            kept.append(split)
        else:
            skipped[k] = reason
    return kept, skipped


def train_candidates(teacher: TrainedModel, student: Student, splits: list[tuple[list[Run], list[Run], str]], name: str,
                     progress: Callable[[str, dict], None] | None = None, candidates: Sequence[str] = CANDIDATES,
                     first_fold: int = 0) -> list[dict[str, TrainedModel]]:
    """``candidates`` (default direct, T0, T4, T8) trained on the fit runs of each fold from
    ``first_fold`` on (validated on its held-out runs): per fold, the models by name. They are
    independent trainings: they go through :func:`costmodel.learn.parallel.training_map` (one
    after another by default, in parallel worker processes or on a cluster; a parallel map
    reports each finished candidate to ``progress`` instead of its epochs)."""
    items = [(k, candidate) for k in range(first_fold, len(splits)) for candidate in candidates]
    mapper = training_map()
    per_epoch = progress if progress is not None and not mapper.parallel else None
    finished = ((lambda index, model: progress("fold{}:{}".format(*items[index]),
                                               {**final_entry(model), "finished": True}))
                if progress is not None and mapper.parallel else None)
    trained = mapper.map(_train_candidate, (teacher, student, splits, per_epoch, name), items, on_done=finished)
    size = len(candidates)
    return [dict(zip(candidates, trained[k * size:(k + 1) * size])) for k in range(len(splits) - first_fold)]


def _train_candidate(shared: tuple, item: tuple[int, str]) -> TrainedModel:
    teacher, student, splits, progress, name = shared
    k, candidate = item
    fit_runs, val_runs, _ = splits[k]
    report = (lambda entry: progress(f"fold{k}:{candidate}", entry)) if progress else None
    return train_variant(teacher, student, candidate, fit_runs, val_runs, report, name)


def _stage_reporter(progress: Progress | None, stages: list[str], epochs: int) -> Callable[[str, dict], None] | None:
    """Turns per-training epoch dicts into one count over all ``stages`` (each at most
    ``epochs`` long, a finished stage counting ``epochs`` whenever it stopped): stages run one
    after another (a new stage finishes the one before), or in parallel (then only finished
    stages are reported, ``entry["finished"]``), and the count grows either way."""
    if progress is None:
        return None
    total = epochs * len(stages)
    finished: set[str] = set()
    current: list[str] = []

    def report(stage: str, entry: dict) -> None:
        if current and current[-1] != stage:
            finished.add(current[-1])
        current.append(stage)
        if entry.pop("finished", False):
            finished.add(stage)
        done = len(finished) * epochs
        progress({**entry, "epoch": done if stage in finished else done + entry["epoch"], "epochs": total,
                  "stage": stage, "stage_epoch": entry["epoch"]})
    return report
