"""Jobs: training and transfer, run one at a time (by default) in worker processes.

Lifecycle: ``queued → running → succeeded | failed | cancelled``. The service's
:class:`JobRunner` thread claims the oldest queued job, starts ``python -m app.worker`` for
it and watches it; the worker reports progress into the database. Each start of a job is an
*attempt*: a worker writes only while its attempt is the job's current one, so a worker that
outlived its service (it should not: it dies with its parent) cannot overwrite a newer one.

After a restart no job is left ``running``: jobs whose service died are re-queued (resumed
from scratch, the attempt count grows) until ``max_attempts``, then failed with the reason.
"""

from __future__ import annotations

import json
import logging
import math
import os
import subprocess
import sys
import threading
import uuid
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Any, Literal, get_args

from app.db import StoreBusy
from app.jobspec import JobSpec
from app.store import Conflict, NotFound, Store, now
from app.store.base import described

log = logging.getLogger("terrex.jobs")

JobState = Literal["queued", "running", "succeeded", "failed", "cancelled"]
STATES: tuple[JobState, ...] = get_args(JobState)
TERMINAL: frozenset[JobState] = frozenset({"succeeded", "failed", "cancelled"})
JobKind = Literal["train", "transfer", "seed"]  # seed: demo seeding (app.seed), queued by the service itself
KINDS: tuple[JobKind, ...] = get_args(JobKind)
QUEUE_RETRY_AFTER_S = 30  # a queued job waits for minutes-long ones


class QueueFull(Exception):
    """The job queue holds its most jobs (the service answers 429 with ``Retry-After``)."""

    retry_after_s = QUEUE_RETRY_AFTER_S


_PLAIN_COLUMNS = ("id", "kind", "state", "error", "attempt", "created", "started", "finished")


@dataclass(frozen=True)
class JobRecord:
    """A job (``GET /v1/jobs/{id}``): its ``kind`` and ``spec``, its ``state`` (the lifecycle
    in the module docstring), the ``progress`` and outcome (``result`` or ``error``) of its
    current ``attempt`` (0 while it never ran), whether a cancel was requested, and its time
    stamps (``started``: the current attempt's)."""

    id: str
    kind: JobKind
    state: JobState
    spec: JobSpec
    progress: dict[str, Any] | None = described("latest epoch, epochs, loss, val_loss, val_rmse, stage")
    result: dict[str, Any] | None = described("on success: model (name@version) and its metrics")
    error: str | None
    attempt: int
    cancel_requested: bool
    created: str
    started: str | None
    finished: str | None

    def to_dict(self) -> dict[str, Any]:
        """The job as JSON (``spec``: :meth:`JobSpec.to_dict`), the table's plain columns first:
        the key order the ``end`` event of ``/v1/jobs/{id}/events`` has always had."""
        data = asdict(self)
        return {**{key: data.pop(key) for key in _PLAIN_COLUMNS}, **data}


@dataclass(frozen=True)
class JobEvent:
    """An entry of a job's event log: its sequence number ``seq`` (across all jobs), the
    ``event`` (``state`` or ``progress``) and its ``data``."""

    seq: int
    event: str
    data: dict[str, Any]
    created: str


def _record(row) -> JobRecord:
    def decoded(column: str) -> dict | None:
        return json.loads(row[column]) if row[column] else None

    return JobRecord(id=row["id"], kind=row["kind"], state=row["state"],
                     spec=JobSpec.from_dict(json.loads(row["spec"])), progress=decoded("progress"),
                     result=decoded("result"), error=row["error"], attempt=row["attempt"],
                     cancel_requested=bool(row["cancel_requested"]), created=row["created"],
                     started=row["started"], finished=row["finished"])


def _json_safe(value):
    """Progress values as JSON allows them (NaN and infinities become null)."""
    if isinstance(value, float):
        return value if math.isfinite(value) else None
    if isinstance(value, dict):
        return {str(k): _json_safe(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [_json_safe(v) for v in value]
    if hasattr(value, "item"):  # numpy scalars
        return _json_safe(value.item())
    return value


class Jobs:
    """Job records and their event log, in the store's database."""

    def __init__(self, store: Store) -> None:
        self.store = store
        self.db = store.db

    def log_path(self, job_id: str) -> Path:
        """The worker's stdout and stderr."""
        return self.store.root / "logs" / f"{job_id}.log"

    def _event(self, conn, job_id: str, event: str, data: dict) -> None:
        conn.execute("INSERT INTO job_events (job_id, event, data, created) VALUES (?, ?, ?, ?)",
                     (job_id, event, json.dumps(_json_safe(data)), now()))

    def submit(self, kind: JobKind, spec: JobSpec, *, max_queued: int | None = None) -> JobRecord:
        """Queue a job; returns its record. :class:`QueueFull` when ``max_queued`` jobs are
        queued already (counted in the same transaction)."""
        if kind not in KINDS:
            raise ValueError(f"unknown job kind {kind!r}")
        job_id = uuid.uuid4().hex
        with self.db.write() as conn:
            if max_queued is not None:
                queued = conn.execute("SELECT COUNT(*) FROM jobs WHERE state = 'queued'").fetchone()[0]
                if queued >= max_queued:
                    raise QueueFull(f"{queued} jobs are queued, the most this service holds "
                                    f"(TERREX_MAX_QUEUED_JOBS); retry when some have run")
            conn.execute("INSERT INTO jobs (id, kind, spec, state, created) VALUES (?, ?, ?, 'queued', ?)",
                         (job_id, kind, json.dumps(spec.to_dict()), now()))
            self._event(conn, job_id, "state", {"state": "queued"})
        return self.get(job_id)

    def get(self, job_id: str) -> JobRecord:
        row = self.db.one("SELECT * FROM jobs WHERE id = ?", (job_id,))
        if row is None:
            raise NotFound(f"no job {job_id!r}")
        return _record(row)

    def list(self, state: JobState | None = None, kind: JobKind | None = None, limit: int = 100) -> list[JobRecord]:
        """Newest first."""
        sql, params = "SELECT * FROM jobs WHERE 1 = 1", []
        if state:
            sql, params = sql + " AND state = ?", params + [state]
        if kind:
            sql, params = sql + " AND kind = ?", params + [kind]
        rows = self.db.query(sql + " ORDER BY rowid DESC LIMIT ?", (*params, limit))
        return [_record(row) for row in rows]

    def counts(self) -> dict[str, int]:
        """Number of jobs in each state (every state listed)."""
        counts = dict.fromkeys(STATES, 0)
        for row in self.db.query("SELECT state, COUNT(*) AS n FROM jobs GROUP BY state"):
            counts[row["state"]] = row["n"]
        return counts

    def events(self, job_id: str, after: int = 0) -> list[JobEvent]:
        """Events of a job with sequence number > ``after``, oldest first."""
        rows = self.db.query("SELECT * FROM job_events WHERE job_id = ? AND seq > ? ORDER BY seq", (job_id, after))
        return [JobEvent(r["seq"], r["event"], json.loads(r["data"]), r["created"]) for r in rows]

    def request_cancel(self, job_id: str) -> JobRecord:
        """A queued job is cancelled at once; a running one when its runner stops the worker."""
        with self.db.write() as conn:
            row = conn.execute("SELECT state FROM jobs WHERE id = ?", (job_id,)).fetchone()
            if row is None:
                raise NotFound(f"no job {job_id!r}")
            if row["state"] in TERMINAL:
                raise Conflict(f"job {job_id} has already ended ({row['state']})")
            if row["state"] == "queued":
                conn.execute("UPDATE jobs SET state = 'cancelled', error = 'cancelled by request', "
                             "finished = ?, cancel_requested = 1 WHERE id = ?", (now(), job_id))
                self._event(conn, job_id, "state", {"state": "cancelled", "error": "cancelled by request"})
            else:
                conn.execute("UPDATE jobs SET cancel_requested = 1 WHERE id = ?", (job_id,))
        return self.get(job_id)

    def claim_next(self) -> JobRecord | None:
        """Move the oldest queued job to running (a new attempt) and return it."""
        with self.db.write() as conn:
            # rowid: submission order (time stamps tie within a millisecond)
            row = conn.execute("SELECT id FROM jobs WHERE state = 'queued' ORDER BY rowid LIMIT 1").fetchone()
            if row is None:
                return None
            conn.execute("UPDATE jobs SET state = 'running', attempt = attempt + 1, started = ? WHERE id = ?",
                         (now(), row["id"]))
            attempt = conn.execute("SELECT attempt FROM jobs WHERE id = ?", (row["id"],)).fetchone()["attempt"]
            self._event(conn, row["id"], "state", {"state": "running", "attempt": attempt})
        return self.get(row["id"])

    def report(self, job_id: str, attempt: int, progress: dict) -> bool:
        """Record progress of ``attempt``; False when that attempt is no longer current or a
        cancel was requested (the worker should stop)."""
        progress = _json_safe(progress)
        with self.db.write() as conn:
            row = conn.execute("SELECT progress FROM jobs WHERE id = ? AND attempt = ? AND state = 'running' "
                               "AND cancel_requested = 0", (job_id, attempt)).fetchone()
            updated = row is not None
            if updated:  # the job shows the latest value of every key (epoch, loss, stage, ...)
                merged = {**(json.loads(row["progress"]) if row["progress"] else {}), **progress}
                conn.execute("UPDATE jobs SET progress = ? WHERE id = ?", (json.dumps(merged), job_id))
                self._event(conn, job_id, "progress", progress)
        return bool(updated)

    def finish(self, job_id: str, attempt: int, state: JobState, *, result: dict | None = None,
               error: str | None = None) -> bool:
        """End ``attempt`` of a running job; False when it was not the current attempt."""
        if state not in TERMINAL:
            raise ValueError(f"{state!r} is not a final state")
        with self.db.write() as conn:
            updated = conn.execute(
                "UPDATE jobs SET state = ?, result = ?, error = ?, finished = ? "
                "WHERE id = ? AND attempt = ? AND state = 'running'",
                (state, json.dumps(_json_safe(result)) if result is not None else None, error, now(),
                 job_id, attempt)).rowcount
            if updated:
                self._event(conn, job_id, "state", {"state": state, "result": result, "error": error})
        return bool(updated)

    def requeue(self, job_id: str, attempt: int, reason: str, max_attempts: int) -> None:
        """Put an interrupted running attempt back in the queue, or fail it after ``max_attempts``."""
        with self.db.write() as conn:
            if attempt >= max_attempts:
                error = f"{reason}; gave up after {attempt} attempts"
                updated = conn.execute("UPDATE jobs SET state = 'failed', error = ?, finished = ? "
                                       "WHERE id = ? AND attempt = ? AND state = 'running'",
                                       (error, now(), job_id, attempt)).rowcount
                if updated:
                    self._event(conn, job_id, "state", {"state": "failed", "error": error})
            else:
                updated = conn.execute("UPDATE jobs SET state = 'queued', progress = NULL "
                                       "WHERE id = ? AND attempt = ? AND state = 'running'",
                                       (job_id, attempt)).rowcount
                if updated:
                    self._event(conn, job_id, "state", {"state": "queued", "reason": reason})

    def recover(self, max_attempts: int) -> list[str]:
        """At start: no job stays ``running``; each is re-queued or failed with the reason."""
        rows = self.db.query("SELECT id, attempt, cancel_requested FROM jobs WHERE state = 'running'")
        for row in rows:
            if row["cancel_requested"]:
                self.finish(row["id"], row["attempt"], "cancelled", error="cancelled by request")
            else:
                self.requeue(row["id"], row["attempt"], "the service stopped while the job ran", max_attempts)
        return [row["id"] for row in rows]


@dataclass
class _Active:
    job_id: str
    attempt: int
    process: subprocess.Popen  # or a backend's handle with Popen's poll/terminate/kill/wait
    cancelling: bool = False


class JobRunner:
    """A thread of the service that runs queued jobs in worker processes, ``concurrency`` at a time."""

    def __init__(self, store: Store, *, concurrency: int = 1, max_attempts: int = 3, poll_s: float = 0.2,
                 worker_env: dict[str, str] | None = None, backend=None) -> None:
        """``backend``: runs the job kinds it lists elsewhere (``app.ray_jobs.RayJobBackend``:
        ``kinds``, ``start(job)`` → a handle like the worker's Popen); None: all here."""
        self.backend = backend
        self.jobs = Jobs(store)
        self.store = store
        self.concurrency = concurrency
        self.max_attempts = max_attempts
        self.poll_s = poll_s
        self.worker_env = worker_env or {}
        self._active: dict[str, _Active] = {}
        self._stop = threading.Event()
        self._wake = threading.Event()
        self._thread: threading.Thread | None = None

    def start(self) -> None:
        recovered = self.jobs.recover(self.max_attempts)
        if recovered:
            log.warning("recovered %d job(s) interrupted by the last stop: %s", len(recovered), ", ".join(recovered))
        # The thread that starts a worker is its "parent" for PR_SET_PDEATHSIG: this thread
        # lives as long as the service, so workers die with the service, never before.
        self._thread = threading.Thread(target=self._loop, name="terrex-jobs", daemon=True)
        self._thread.start()

    def wake(self) -> None:
        """Look at the queue now (after a submit or a cancel)."""
        self._wake.set()

    def stop(self, timeout_s: float = 10.0) -> None:
        """Stop the workers; their jobs go back to the queue for the next start."""
        self._stop.set()
        self._wake.set()
        if self._thread is not None:
            self._thread.join(timeout_s)

    def _loop(self) -> None:
        try:
            while not self._stop.is_set():
                try:
                    self._tick()
                except StoreBusy as exc:  # another writer holds the lock: the next tick retries
                    log.warning("job runner: %s", exc)
                except Exception:  # keep serving jobs; the next tick retries
                    log.exception("job runner tick failed")
                self._wake.wait(self.poll_s)
                self._wake.clear()
        finally:
            self._shutdown_workers()

    def _tick(self) -> None:
        for active in list(self._active.values()):
            self._watch(active)
        while len(self._active) < self.concurrency and not self._stop.is_set():
            job = self.jobs.claim_next()
            if job is None:
                break
            self._active[job.id] = self._spawn(job)

    def _spawn(self, job: JobRecord) -> _Active:
        if self.backend is not None and job.kind in self.backend.kinds:
            log.info("job %s (%s) attempt %d: %s", job.id, job.kind, job.attempt, type(self.backend).__name__)
            return _Active(job.id, job.attempt, self.backend.start(job))
        log_path = self.jobs.log_path(job.id)
        log_path.parent.mkdir(parents=True, exist_ok=True)
        command = [sys.executable, "-m", "app.worker", "--data-dir", str(self.store.root), "--job", job.id,
                   "--attempt", str(job.attempt), "--parent", str(os.getpid())]
        with open(log_path, "ab") as out:
            process = subprocess.Popen(command, stdout=out, stderr=subprocess.STDOUT, stdin=subprocess.DEVNULL,
                                       env={**os.environ, **self.worker_env})
        log.info("job %s (%s) attempt %d: worker pid %d", job.id, job.kind, job.attempt, process.pid)
        return _Active(job.id, job.attempt, process)

    def _watch(self, active: _Active) -> None:
        status = active.process.poll()
        if status is None:
            if not active.cancelling and self.jobs.get(active.job_id).cancel_requested:
                active.cancelling = True
                active.process.terminate()
            return
        # Forgotten only once its outcome is recorded: a store busy now is retried next tick.
        if active.cancelling:
            self.jobs.finish(active.job_id, active.attempt, "cancelled", error="cancelled by request")
        else:  # a worker records its own outcome; this only catches a worker that died without one
            self.jobs.finish(active.job_id, active.attempt, "failed",
                             error=f"worker exited with status {status}: {self._log_tail(active.job_id)}")
        del self._active[active.job_id]

    def _log_tail(self, job_id: str, lines: int = 5) -> str:
        try:
            text = self.jobs.log_path(job_id).read_text(errors="replace")
        except OSError:
            return "(no log)"
        return " | ".join(text.strip().splitlines()[-lines:]) or "(empty log)"

    def _shutdown_workers(self) -> None:
        for active in list(self._active.values()):
            active.process.terminate()
        for active in list(self._active.values()):
            try:
                active.process.wait(5)
            except subprocess.TimeoutExpired:
                active.process.kill()
                active.process.wait()
            if active.cancelling:
                self.jobs.finish(active.job_id, active.attempt, "cancelled", error="cancelled by request")
            else:  # an orderly stop is no fault of the job: it never counts towards max_attempts
                self.jobs.requeue(active.job_id, active.attempt, "the service stopped while the job ran",
                                  sys.maxsize)
        self._active.clear()
