"""Training an ensemble (``costmodel.model.ensemble``): ``M`` trainings of one recipe, member
``k`` with seed ``seed + k`` — its own initialisation, batch order and, above all, its own
validation terrains (``costmodel.learn.splits.validation_split`` draws them with the seed).
The members are of the architecture the recipe names (``architecture_id``; None: the robot's
default, ``costmodel.learn.architectures``): ``terrex-cnn-v1`` members make a ``CostModel``,
``terrex-fourier-v1`` ones a ``HeadingModel`` with σ per heading bin.

The members are independent trainings: they run in parallel worker processes (one torch
thread each), or as tasks of a parallel training map where one is in force
(``costmodel.learn.parallel``: a Ray cluster), or one after another in this process. Every
member seeds itself, so the ensemble is the same whichever way it was trained; the robot is
passed as a value (a custom robot's profile travels to the workers with the other arguments).
"""

from __future__ import annotations

import queue
import threading
from collections.abc import Callable
from concurrent.futures import ProcessPoolExecutor

from costmodel.core.errors import TerrexError
from costmodel.core.processes import TRAINING_PRELOAD, forkserver_context
from costmodel.core.traversability import TRAVERSABLE
from costmodel.learn.cards import final_entry
from costmodel.learn.parallel import init_training_process, training_map
from costmodel.learn.pooled_calibration import pool_members
from costmodel.learn.recipe import DEFAULT_RECIPE
from costmodel.learn.training import TrainedModel, train
from costmodel.model.members import combine


def _train_member(arguments: tuple) -> TrainedModel:
    runs, kwargs, member, events = arguments

    def progress(entry: dict) -> None:
        if events is not None:
            events.put((member, entry))

    return train(runs, progress=progress, **kwargs)


def _train_seeded(shared: tuple, seed: int) -> TrainedModel:
    """One member, trained as a task of a parallel training map."""
    runs, kwargs = shared
    return train(runs, seed=seed, **kwargs)


def train_ensemble(runs: list, *, members: int, workers: int = 2, seed: int = 0,
                   progress: Callable[[dict], None] | None = None, **train_kwargs) -> TrainedModel:
    """An ensemble of ``members`` models trained by ``costmodel.train(runs, seed=seed + k,
    **train_kwargs)``, ``workers`` at a time in worker processes (1: in this process); where a
    parallel training map is in force (``costmodel.learn.parallel``: a Ray cluster), each member
    is one of its tasks instead. ``progress`` gets each member's epoch dicts with ``member``
    (0-based) added (through a parallel map: its last epoch's, as it finishes); an exception
    it raises ends the relay of progress and is raised once the members are done. Returns the
    combined model (``costmodel.model.members.combine``)."""
    if isinstance(members, bool) or not isinstance(members, int) or members < 2:
        raise TerrexError(f"an ensemble needs at least 2 members, got {members!r}")
    if isinstance(workers, bool) or not isinstance(workers, int) or workers < 1:
        raise TerrexError(f"workers must be a positive integer, got {workers!r}")
    if train_kwargs.get("val_runs") is not None:
        raise TerrexError("ensemble members draw their own validation terrains; do not pass val_runs")
    seeds = [seed + k for k in range(members)]
    mapper = training_map()
    if mapper.parallel:
        finished = (lambda k, model: progress({**final_entry(model), "member": k})) if progress else None
        trained = mapper.map(_train_seeded, (runs, train_kwargs), seeds, on_done=finished)
    elif workers == 1:
        trained = [train(runs, seed=s, progress=(lambda e, k=k: progress({**e, "member": k})) if progress else None,
                         **train_kwargs) for k, s in enumerate(seeds)]
    else:
        trained = _train_in_processes(runs, train_kwargs, seeds, min(workers, members), progress)
    if train_kwargs.get("cost") == TRAVERSABLE and train_kwargs.get("calibration_scope") == "ensemble":
        trained = pool_members(trained, runs, seeds, train_kwargs.get("val_fraction", DEFAULT_RECIPE.val_fraction),
                               train_kwargs.get("calibration", DEFAULT_RECIPE.calibration),
                               train_kwargs.get("val_split", DEFAULT_RECIPE.val_split))
    return combine(trained, seeds=seeds, name=train_kwargs.get("name"))


def _train_in_processes(runs: list, train_kwargs: dict, seeds: list[int], workers: int,
                        progress: Callable[[dict], None] | None) -> list[TrainedModel]:
    """The members in ``workers`` processes forked from this process's forkserver (which imports
    torch and the training modules once: ``costmodel.core.processes``; a spawned worker imported
    them itself, 4-5 CPU-s each), their epochs relayed to ``progress`` in this process (the first
    exception ``progress`` raises is raised after the members end)."""
    context = forkserver_context(TRAINING_PRELOAD)
    failed: list[BaseException] = []
    with context.Manager() as manager:
        events = manager.Queue() if progress else None
        stop = threading.Event()

        def relay() -> None:
            while not stop.is_set() or (events is not None and not events.empty()):
                try:
                    member, entry = events.get(timeout=0.1)
                except queue.Empty:
                    continue
                if not failed:
                    try:
                        progress({**entry, "member": member})
                    except BaseException as exc:  # noqa: BLE001 - re-raised in the caller's thread below
                        failed.append(exc)

        relayer = threading.Thread(target=relay, daemon=True) if progress else None
        if relayer:
            relayer.start()
        try:
            with ProcessPoolExecutor(max_workers=workers, mp_context=context,
                                     initializer=init_training_process) as pool:
                trained = list(pool.map(_train_member, [(runs, {**train_kwargs, "seed": s}, k, events)
                                                        for k, s in enumerate(seeds)]))
        finally:
            stop.set()
            if relayer:
                relayer.join()
    if failed:
        raise failed[0]
    return trained
