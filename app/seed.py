"""Demo seeding: on a first start, demo models for scarab2 and spot from simulated runs.

Each demo robot gets one ``seed`` job (run by the job runner like any training, so it is
visible at ``/v1/jobs``, reports progress, and survives a restart): simulate runs with
``costmodel.sim.simulate_runs``, store them as datasets, train with ``costmodel.train`` for a
few epochs, and register the result as model ``<robot>`` with alias ``default``. The store
is the cache: a later start finds the aliases and does nothing.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

from app.jobs import TERMINAL, JobRecord, Jobs
from app.jobspec import JobSpec, Simulate
from app.refs import DEFAULT_ALIAS
from app.store import Store
from costmodel import get_robot, write_run
from costmodel.core.errors import TerrexError

DEMO_ROBOTS = ("scarab2", "spot")


@dataclass(frozen=True)
class SeedConfig:
    """How much demo data and training: sized to finish in well under 2 minutes on 2 cores."""

    runs: int = 4
    epochs: int = 8
    size_m: float = 20.0
    seed: int = 0


def _seed_jobs(jobs: Jobs) -> dict[str, JobRecord]:
    """The newest seed job of each demo robot."""
    newest: dict[str, JobRecord] = {}
    for job in jobs.list(kind="seed", limit=1000):
        newest.setdefault(job.spec.robot, job)
    return newest


def _has_default(store: Store, robot: str) -> bool:
    try:
        store.resolve(f"{robot}@{DEFAULT_ALIAS}")
    except TerrexError:
        return False
    return True


def ensure_seeded(store: Store, jobs: Jobs, config: SeedConfig) -> list[JobRecord]:
    """Queue a seed job for each demo robot that has no default model and no live seed job."""
    submitted = []
    newest = _seed_jobs(jobs)
    for robot in DEMO_ROBOTS:
        job = newest.get(robot)
        if _has_default(store, robot) or (job is not None and job.state not in TERMINAL):
            continue
        profile = get_robot(robot)
        spec = JobSpec(robot=robot, cost=profile.default_cost, name=robot, channels=list(profile.channels),
                       window=profile.window, epochs=config.epochs, seed=config.seed, alias=DEFAULT_ALIAS,
                       simulate=Simulate(runs=config.runs, size_m=config.size_m, seed=config.seed))
        submitted.append(jobs.submit("seed", spec))
    return submitted


def seed_status(store: Store, jobs: Jobs) -> tuple[bool, dict]:
    """(ready, per-robot detail): ready when every demo robot has a default model."""
    newest = _seed_jobs(jobs)
    detail = {}
    for robot in DEMO_ROBOTS:
        if _has_default(store, robot):
            detail[robot] = {"state": "ready", "model": str(store.resolve(f"{robot}@{DEFAULT_ALIAS}"))}
            continue
        job = newest.get(robot)
        if job is None:
            detail[robot] = {"state": "missing"}
        else:
            detail[robot] = {"state": f"seeding {job.state}", "job": job.id, "progress": job.progress,
                             "error": job.error}
    return all(d["state"] == "ready" for d in detail.values()), detail


def prepare_seed_job(store: Store, spec: JobSpec, progress: Callable[[dict], None]) -> JobSpec:
    """Simulate the demo runs of a seed job's ``spec``, store them as datasets, and return the
    spec reading them (ready for training). Runs are deterministic for the seed, so a re-run
    finds the datasets already stored."""
    from costmodel.sim import simulate_runs

    sim = spec.simulate
    progress({"stage": "simulating", "runs": sim.runs})
    runs = simulate_runs(spec.robot, sim.runs, sim.seed, size_m=sim.size_m)
    datasets = []
    for run in runs:
        tmp = store.temp_file(".h5")
        write_run(tmp, run)
        record, _ = store.add_dataset(tmp, filename=f"demo-{spec.robot}-{len(datasets)}.h5")
        datasets.append(record.id)
    progress({"stage": "training", "datasets": len(datasets)})
    return spec.with_datasets(datasets)
