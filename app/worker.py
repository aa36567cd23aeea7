"""The job worker process: ``python -m app.worker --data-dir D --job ID --attempt N``.

Runs one attempt of one job (train, transfer or demo seeding) with the cores' public APIs
(`costmodel.train`, `costmodel.transfer`), reports each epoch's progress into the store's
database and registers the resulting model version. Started by :class:`app.jobs.JobRunner`;
it dies with the service that started it (Linux ``PR_SET_PDEATHSIG``).

A job reads its inputs (the robot's profile, its run files, its teacher) before it imports the
training stack (torch and the networks: about 4.6 of a failing job's 7.75 CPU-seconds), so a
job whose inputs are gone fails in a fraction of that, with the same message.
"""

from __future__ import annotations

import argparse
import ctypes
import logging
import os
import shutil
import signal
import sys
import traceback
from typing import TYPE_CHECKING

from app.jobs import JobRecord, Jobs
from app.jobspec import JobSpec
from app.store import ModelVersionRecord, Store
from costmodel.core.errors import TerrexError
from costmodel.core.traversability import TRAVERSABLE
from costmodel.core.robots import RobotProfile
from costmodel.core.run import Run

if TYPE_CHECKING:  # a type only: the recipe module imports the sample extraction (numba)
    from costmodel.learn.recipe import Progress

log = logging.getLogger("terrex.worker")
DEFAULT_ENSEMBLE_WORKERS = 2


class Stopped(Exception):
    """This attempt is no longer wanted (cancelled, or superseded by a newer attempt)."""


def die_with_parent(parent_pid: int) -> None:
    """Ask the kernel to kill this process when the thread that started it ends; exit now if
    that already happened."""
    if sys.platform.startswith("linux"):
        try:
            ctypes.CDLL("libc.so.6", use_errno=True).prctl(1, signal.SIGKILL)  # PR_SET_PDEATHSIG
        except OSError:
            pass
    if os.getppid() != parent_pid:
        sys.exit(3)


def register_model(store: Store, job: JobRecord, model, stage: Progress) -> ModelVersionRecord:
    """Save ``model`` as the next version of the job's model name (and set its alias)."""
    spec = job.spec
    folder = store.temp_folder()
    try:
        model.save(folder)
        version = store.add_model_version(spec.name, folder, job=job.id)
    finally:
        shutil.rmtree(folder, ignore_errors=True)
    if spec.alias:
        store.set_alias(spec.name, spec.alias, version.version)
    stage({"stage": "registered", "model": version.ref})
    return version


def result_of(version: ModelVersionRecord) -> dict:
    """A job's result: the model reference and what its card says about the training."""
    card = version.card
    return {"model": version.ref, "name": version.name, "version": version.version,
            **{key: card[key] for key in ("metrics", "lineage", "negative_transfer") if key in card}}


def job_robot(spec: JobSpec) -> RobotProfile:
    """The job's robot: built in, or its pinned custom profile (passed to training and transfer
    as a value: ``robot=profile``)."""
    from costmodel.core.robots import ROBOTS
    from costmodel.io.profiles import profile_from_dict

    if spec.robot in ROBOTS:
        return ROBOTS[spec.robot]
    if spec.profile is None:
        raise TerrexError(f"robot {spec.robot!r} is not built in and the job records no profile for it")
    return profile_from_dict(spec.robot, spec.profile)


def ensemble_workers(members: int) -> int:
    """Processes an ensemble job trains its members in: ``TERREX_ENSEMBLE_WORKERS`` (default 2,
    as ``terrex train --workers``), at most one per member."""
    return max(1, min(members, int(os.environ.get("TERREX_ENSEMBLE_WORKERS", DEFAULT_ENSEMBLE_WORKERS))))


def check_layers(runs: list[Run], channels: list[str]) -> None:
    """Each run's map has every layer of ``channels`` or can derive it (``costmodel.model.derived``):
    else the error the training's sampling gives (``TerrainMap.layer``'s, naming the layer and
    those present), before the training stack is imported."""
    from costmodel.model.derived import derived_of, missing_layers

    for run in runs:
        for name in missing_layers(run.map, channels, derived_of(channels)):
            run.map.layer(name)  # raises: one wording of the error, the map's own


def run_train(store: Store, spec: JobSpec, progress: Progress) -> object:
    """Train (``costmodel.train``, or an ensemble whose members train in parallel processes) as
    ``spec`` says; the card records the robot's profile (``costmodel.io.profiles.with_profile``).
    The robot and the runs are read and the runs' layers checked first, the training stack
    imported once they are."""
    from costmodel.io.profiles import with_profile

    profile = job_robot(spec)
    runs = [store.load_run(d) for d in spec.datasets]
    val_runs = [store.load_run(d) for d in spec.val_datasets] or None
    check_layers([*runs, *(val_runs or [])], spec.channels if spec.channels is not None else list(profile.channels))
    from costmodel import train
    common = dict(robot=profile, cost=spec.cost, channels=spec.channels, epochs=spec.epochs, seed=spec.seed,
                  progress=progress, window=spec.window, **spec.recipe)
    if spec.ensemble > 1:
        from costmodel.learn.ensembles import train_ensemble

        model = train_ensemble(runs, members=spec.ensemble, workers=ensemble_workers(spec.ensemble), **common)
    else:
        model = train(runs, val_runs=val_runs, **common)
    if spec.cost == TRAVERSABLE:   # the calibration terrex train chooses: Platt or a stack (costmodel.learn.stacking)
        from costmodel.learn.stacking import with_stack

        model = with_stack(model, runs, seed=spec.seed, footprint=profile.footprint, options=spec.recipe,
                           val_runs=val_runs)
    return with_profile(model, profile)


def run_transfer(store: Store, spec: JobSpec, progress: Progress) -> object:
    """Transfer the spec's teacher (``costmodel.transfer``) to its robot; the card records the
    robot's profile. The robot, the teacher's folder and the runs are read first, the training
    stack imported once they are."""
    from costmodel.io.profiles import with_profile

    profile = job_robot(spec)
    _, teacher_dir = store.model_dir(spec.teacher)
    runs = [store.load_run(d) for d in spec.datasets]
    from costmodel import load_model, transfer
    model = transfer(load_model(teacher_dir), runs, robot=profile, cost=spec.cost, channels=spec.channels,
                     frozen=spec.frozen, epochs=spec.epochs, seed=spec.seed, progress=progress, **spec.recipe)
    return with_profile(model, profile)


# What a job of each kind runs on its spec (a seed job trains, once its runs are stored)
RUNNERS = {"train": run_train, "transfer": run_transfer, "seed": run_train}


def run_job(store: Store, jobs: Jobs, job: JobRecord) -> dict:
    """Run one attempt of ``job``; returns its result (raises on failure)."""

    def progress(update: dict) -> None:
        if not jobs.report(job.id, job.attempt, dict(update)):
            raise Stopped()

    done = store.model_made_by(job.id)  # an earlier attempt registered it, then died
    if done is not None:
        return result_of(done)
    spec = job.spec
    if job.kind == "seed":
        from app.seed import prepare_seed_job

        spec = prepare_seed_job(store, spec, progress)
    model = RUNNERS[job.kind](store, spec, progress)
    return result_of(register_model(store, job, model, progress))


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="python -m app.worker", description=__doc__)
    parser.add_argument("--data-dir", required=True)
    parser.add_argument("--job", required=True)
    parser.add_argument("--attempt", type=int, required=True)
    parser.add_argument("--parent", type=int, required=True)
    args = parser.parse_args(argv)
    die_with_parent(args.parent)
    logging.basicConfig(level=logging.INFO, format="%(asctime)s worker %(levelname)s %(message)s")
    threads = os.environ.get("TERREX_JOB_THREADS")
    if threads:
        import torch

        torch.set_num_threads(int(threads))
    store = Store(args.data_dir)
    jobs = Jobs(store)
    job = jobs.get(args.job)
    if job.state != "running" or job.attempt != args.attempt:
        log.info("job %s attempt %d is not current (%s, attempt %d); nothing to do",
                 args.job, args.attempt, job.state, job.attempt)
        return 0
    log.info("job %s (%s) attempt %d starts: %s", job.id, job.kind, args.attempt, job.spec.to_dict())
    try:
        result = run_job(store, jobs, job)
    except Stopped:
        log.info("job %s attempt %d stopped", args.job, args.attempt)
        return 0
    except TerrexError as exc:
        jobs.finish(args.job, args.attempt, "failed", error=str(exc))
        log.info("job %s failed: %s", args.job, exc)
        return 0
    except Exception as exc:  # noqa: BLE001 - a bug in a core: keep the reason on the job, the trace in the log
        traceback.print_exc()
        jobs.finish(args.job, args.attempt, "failed", error=f"internal error: {type(exc).__name__}: {exc}")
        return 1
    jobs.finish(args.job, args.attempt, "succeeded", result=result)
    log.info("job %s succeeded: %s", args.job, result)
    return 0


if __name__ == "__main__":
    sys.exit(main())
