"""Training and transfer jobs as Ray tasks: a job backend beside the local worker processes.

``terrex serve --jobs ray[:ADDRESS]`` (or ``TERREX_JOBS``) hands the runner's train and
transfer jobs to :class:`RayJobBackend` (demo seeding, which writes simulated runs into the
store, stays a local worker process). The job resource, its states, attempts and events
are the ones of :mod:`app.jobs`; what differs is where the training runs and how its
outcome gets back, with no shared filesystem:

* **inputs** — the service (the Ray driver) puts the job's run files and, for a transfer,
  the teacher's artifact into the object store; the task writes them into a temporary
  folder and runs the worker's own ``run_train`` / ``run_transfer`` (:mod:`app.worker`) on
  them; the candidates of ``frozen="auto"`` run as tasks of their own
  (:func:`costmodel.learn.ray_support.parallel_trainings`);
* **progress** — the task sends each epoch's dict to a :class:`JobEvents` actor (one per
  service); the runner's tick drains it into the store (``Jobs.report``), as the worker does;
* **result** — the task returns the model's files; the service registers the version and
  finishes the job (``register_model``, ``result_of``: the worker's own steps);
* **cancel** — ``ray.cancel(force=True)`` (it reaches auto's candidate tasks too);
* **a worker that dies** — Ray runs the task again (``TERREX_RAY_MAX_RETRIES``, default 3,
  from the first epoch: its progress events restart), then the job fails saying so;
* **restart** — the service owns its tasks: when it dies, Ray ends them (as a local worker
  dies with its service), and on the next start the store's recovery requeues the job or
  fails it after ``max_attempts`` (:meth:`app.jobs.Jobs.recover`). Only the service writes
  the store, and only for a job's current attempt, so a task that outlives its service by
  Ray Client's reconnect grace period changes nothing.
"""

from __future__ import annotations

import logging
import os
import signal
import socket
import subprocess
import tempfile
import time
import traceback
from pathlib import Path

from app.jobs import JobRecord, Jobs
from app.store import Store
from costmodel.io.model_files import CARD_FILE, WEIGHTS_FILE
from app.worker import RUNNERS, register_model, result_of
from costmodel import read_run
from costmodel.core.errors import TerrexError
from costmodel.learn.ray_support import (LOCAL, MAX_RETRIES, RaySession, check_address, connect, import_ray,
                                   parallel_trainings, remote, task_error, task_threads)

log = logging.getLogger("terrex.jobs.ray")

RAY_KINDS = frozenset({"train", "transfer"})


def parse_jobs(value: str) -> str | None:
    """``--jobs`` / ``TERREX_JOBS``: ``local`` → None (worker processes); ``ray`` → ``local``
    (a Ray instance started by the service); ``ray:ADDRESS`` → ADDRESS."""
    if value == "local":
        return None
    if value == "ray":
        return LOCAL
    if value.startswith("ray:") and value[4:]:
        return check_address(value[4:])
    raise TerrexError(f"jobs backend {value!r}: give local, ray, or ray:ADDRESS (auto, HOST:PORT, ray://HOST:PORT)")


class JobEvents:
    """The actor jobs' tasks report progress into, by ``job/attempt`` key; the service takes them."""

    def __init__(self) -> None:
        self.events: dict[str, list[dict]] = {}

    def put(self, key: str, entry: dict) -> None:
        self.events.setdefault(key, []).append(entry)

    def take(self, key: str) -> list[dict]:
        return self.events.pop(key, [])


class ShippedInputs:
    """What a job's training reads of the store (``load_run``, ``model_dir``), from files that
    came through the object store, in a temporary folder of the task."""

    def __init__(self, root: Path, inputs: dict) -> None:
        self.root = root
        self.inputs = inputs

    def _write(self, folder: Path, refs: dict) -> Path:
        folder.mkdir(parents=True, exist_ok=True)
        for name, data in zip(refs, import_ray().get(list(refs.values()))):
            (folder / name).write_bytes(data)
        return folder

    def load_run(self, dataset_id: str):
        folder = self._write(self.root / "datasets" / dataset_id, {"run.h5": self.inputs["datasets"][dataset_id]})
        return read_run(folder / "run.h5")

    def model_dir(self, ref: str) -> tuple[str, Path]:
        return ref, self._write(self.root / "teacher", self.inputs["teacher"])


def run_job_task(job: JobRecord, inputs: dict, events, threads: int) -> dict[str, bytes]:
    """In the Ray worker: one attempt of a train or transfer job; returns the model's files."""
    ray = import_ray()
    task_threads(threads)
    key = f"{job.id}/{job.attempt}"
    last = [events.put.remote(key, {"stage": "started", "host": socket.gethostname()})]

    def progress(entry: dict) -> None:
        last[0] = events.put.remote(key, dict(entry))

    with tempfile.TemporaryDirectory(prefix="terrex-job-") as tmp, parallel_trainings():
        model = RUNNERS[job.kind](ShippedInputs(Path(tmp), inputs), job.spec, progress)
        folder = model.save(Path(tmp) / "model")
        files = {name: (folder / name).read_bytes() for name in (WEIGHTS_FILE, CARD_FILE)}
    ray.get(last[0])  # actor calls run in order: every progress entry is in before the result
    return files


class SavedModel:
    """A trained model's files, saved as ``CostModel.save`` would (what ``register_model`` needs)."""

    def __init__(self, files: dict[str, bytes]) -> None:
        self.files = files

    def save(self, folder: Path) -> Path:
        folder = Path(folder)
        folder.mkdir(parents=True, exist_ok=True)
        for name, data in self.files.items():
            (folder / name).write_bytes(data)
        return folder


class RayJob:
    """One attempt of a job on Ray, behind the part of ``subprocess.Popen``'s interface that
    :class:`app.jobs.JobRunner` uses (``poll``, ``terminate``, ``kill``, ``wait``). ``poll``
    records the task's progress and, when it has ended, its outcome in the store, then
    returns an exit status as a worker would: 0 when the job's end is recorded, negative for
    a cancelled task, 1 for a failure the runner should record."""

    def __init__(self, backend: RayJobBackend, job: JobRecord, ref) -> None:
        self.backend = backend
        self.job = job
        self.ref = ref
        self.returncode: int | None = None
        self.pid = None

    @property
    def key(self) -> str:
        return f"{self.job.id}/{self.job.attempt}"

    def poll(self) -> int | None:
        if self.returncode is None and self.ref is not None:
            ray = import_ray()
            ended = bool(ray.wait([self.ref], timeout=0)[0])
            self._record_progress()
            if ended:
                self.returncode = self._record_outcome()
        return self.returncode

    def _record_progress(self) -> None:
        jobs, ray = self.backend.jobs, import_ray()
        try:
            entries = ray.get(self.backend.events.take.remote(self.key), timeout=30)
        except ray.exceptions.RayError as exc:  # progress is lost, the job is not
            log.warning("job %s: progress not read from Ray: %s", self.job.id, exc)
            return
        for entry in entries:
            if not jobs.report(self.job.id, self.job.attempt, entry):
                self.terminate()  # cancelled, or no longer the current attempt
                return

    def _record_outcome(self) -> int:
        ray, jobs = import_ray(), self.backend.jobs
        job_id, attempt = self.job.id, self.job.attempt
        try:
            files = ray.get(self.ref)
        except ray.exceptions.TaskCancelledError:
            return -signal.SIGTERM
        except ray.exceptions.RayError as exc:
            error = task_error(exc, "the job", self.backend.max_retries)
            if isinstance(error, TerrexError):
                jobs.finish(job_id, attempt, "failed", error=str(error))
                self.backend.log(job_id, f"failed: {error}")
                return 0
            cause = getattr(exc, "cause", None) or exc
            jobs.finish(job_id, attempt, "failed", error=f"internal error: {type(cause).__name__}: {cause}")
            self.backend.log(job_id, "".join(traceback.format_exception(exc)))
            return 1

        def stage(update: dict) -> None:
            jobs.report(job_id, attempt, update)

        version = register_model(self.backend.store, self.job, SavedModel(files), stage)
        jobs.finish(job_id, attempt, "succeeded", result=result_of(version))
        self.backend.log(job_id, f"succeeded: {version.ref}")
        return 0

    def terminate(self) -> None:
        if self.ref is not None and self.returncode is None:
            import_ray().cancel(self.ref, force=True)

    kill = terminate

    def wait(self, timeout: float | None = None) -> int:
        deadline = None if timeout is None else time.monotonic() + timeout
        while self.poll() is None:
            if deadline is not None and time.monotonic() > deadline:
                raise subprocess.TimeoutExpired(f"ray task terrex-job-{self.job.id}", timeout)
            time.sleep(0.05)
        return self.returncode


class RayJobBackend:
    """Runs the runner's train and transfer jobs as Ray tasks (see the module docstring)."""

    kinds = RAY_KINDS

    def __init__(self, store: Store, session: RaySession, *, max_retries: int = MAX_RETRIES,
                 threads: int | None = None) -> None:
        self.store = store
        self.jobs = Jobs(store)
        self.session = session
        self.max_retries = max_retries
        self.threads = threads or int(os.environ.get("TERREX_JOB_THREADS") or 1)
        self._events = None

    @property
    def events(self):
        """The progress actor (started on first use; it lives as long as the service, and is
        restarted where its node fails: the progress reported meanwhile is lost, the job is not)."""
        if self._events is None:
            actor = import_ray().remote(num_cpus=0, max_restarts=-1, max_task_retries=-1)(JobEvents)
            self._events = actor.remote()
        return self._events

    def log(self, job_id: str, line: str) -> None:
        """A line in the job's log (what the runner quotes when a job ends without an outcome)."""
        path = self.jobs.log_path(job_id)
        path.parent.mkdir(parents=True, exist_ok=True)
        with open(path, "a", encoding="utf-8") as out:
            out.write(f"{time.strftime('%Y-%m-%d %H:%M:%S')} ray: {line.rstrip()}\n")

    def start(self, job: JobRecord) -> RayJob:
        """Submit one attempt of ``job``; its inputs go to the object store."""
        handle = RayJob(self, job, None)
        done = self.store.model_made_by(job.id)  # an earlier attempt registered it, then the service died
        if done is not None:
            self.jobs.finish(job.id, job.attempt, "succeeded", result=result_of(done))
            handle.returncode = 0
            return handle
        ray = import_ray()
        spec = job.spec
        datasets = spec.datasets + spec.val_datasets
        inputs = {"datasets": {d: ray.put(self.store.dataset_path(d).read_bytes()) for d in datasets}, "teacher": None}
        if spec.teacher:
            _, folder = self.store.model_dir(spec.teacher)
            inputs["teacher"] = {name: ray.put((folder / name).read_bytes()) for name in (WEIGHTS_FILE, CARD_FILE)}
        task = remote(run_job_task).options(name=f"terrex-job-{job.id}", max_retries=self.max_retries)
        handle.ref = task.remote(job, inputs, self.events, self.threads)
        self.log(job.id, f"attempt {job.attempt} submitted to Ray at {self.session.address}")
        return handle

    def close(self) -> None:
        self.session.close()


def job_backend(value: str, store: Store) -> RayJobBackend | None:
    """The backend ``--jobs``/``TERREX_JOBS`` asks for (None: local worker processes only)."""
    address = parse_jobs(value)
    if address is None:
        return None
    return RayJobBackend(store, connect(address))
