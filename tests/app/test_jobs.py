"""Job records and the runner: attempts fence stale workers, cancel, recovery after a stop,
and real worker processes whose failures end up on the job."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

from tests.testkit.timing import loaded_limit

from app.jobs import JobRecord, JobRunner, Jobs
from app.jobspec import JobSpec
from app.store import Conflict, NotFound, Store


@pytest.fixture()
def jobs(tmp_path):
    return Jobs(Store(tmp_path / "data"))


def spec(**extra) -> JobSpec:
    return JobSpec(**{"robot": "scarab2", "cost": "velocity", "datasets": ["0" * 64], "epochs": 1, "name": "scarab2",
                      **extra})


def wait_state(jobs: Jobs, job_id: str, states: set[str], timeout_s: float = 120.0) -> JobRecord:
    """The job once in one of ``states``; ``timeout_s`` a hang guard on an idle machine, scaled
    by the load per core (a worker is a fresh Python that imports torch first)."""
    deadline = time.monotonic() + loaded_limit(timeout_s)
    while time.monotonic() < deadline:
        job = jobs.get(job_id)
        if job.state in states:
            return job
        time.sleep(0.1)
    raise AssertionError(f"job {job_id} stayed {jobs.get(job_id).state}")


def test_attempts_fence_stale_workers(jobs):
    job = jobs.submit("train", spec())
    assert job.state == "queued" and job.attempt == 0
    running = jobs.claim_next()
    assert running.id == job.id and running.state == "running" and running.attempt == 1
    assert jobs.claim_next() is None
    assert jobs.report(job.id, 1, {"epoch": 1, "loss": 12.5, "val_rmse": float("nan")})
    assert jobs.get(job.id).progress == {"epoch": 1, "loss": 12.5, "val_rmse": None}
    jobs.requeue(job.id, 1, "service stopped", max_attempts=3)
    assert jobs.claim_next().attempt == 2
    assert not jobs.report(job.id, 1, {"epoch": 2})  # the first attempt's worker is stale
    assert not jobs.finish(job.id, 1, "succeeded", result={"model": "x@1"})
    assert jobs.finish(job.id, 2, "succeeded", result={"model": "scarab2@1"})
    done = jobs.get(job.id)
    assert done.state == "succeeded" and done.result == {"model": "scarab2@1"} and done.finished
    events = jobs.events(job.id)
    assert [e.data.get("state") for e in events if e.event == "state"] == \
        ["queued", "running", "queued", "running", "succeeded"]
    assert jobs.events(job.id, after=events[-2].seq) == events[-1:]


def test_cancel(jobs):
    queued = jobs.submit("train", spec())
    assert jobs.request_cancel(queued.id).state == "cancelled"
    with pytest.raises(Conflict):
        jobs.request_cancel(queued.id)
    with pytest.raises(NotFound):
        jobs.request_cancel("f" * 32)
    running = jobs.submit("train", spec())
    jobs.claim_next()
    assert jobs.request_cancel(running.id).cancel_requested
    assert not jobs.report(running.id, 1, {"epoch": 1})  # tells the worker to stop


def test_recovery_requeues_then_gives_up_with_a_reason(jobs):
    job = jobs.submit("train", spec())
    for _attempt in (1, 2):
        jobs.claim_next()
        assert jobs.recover(max_attempts=3) == [job.id]
        assert jobs.get(job.id).state == "queued"
    jobs.claim_next()
    jobs.recover(max_attempts=3)
    failed = jobs.get(job.id)
    assert failed.state == "failed" and "gave up after 3 attempts" in failed.error
    assert jobs.counts() == {"queued": 0, "running": 0, "succeeded": 0, "failed": 1, "cancelled": 0}


def test_runner_runs_workers_one_at_a_time_and_records_their_failures(jobs):
    runner = JobRunner(jobs.store, poll_s=0.05)
    runner.start()
    try:
        first = jobs.submit("train", spec())
        second = jobs.submit("train", spec())
        runner.wake()
        failed = wait_state(jobs, first.id, {"failed", "succeeded"})
        assert failed.state == "failed" and "no dataset" in failed.error
        assert "no dataset" in jobs.log_path(first.id).read_text()
        later = wait_state(jobs, second.id, {"failed", "succeeded"})
        assert later.state == "failed" and later.started >= failed.finished  # one at a time
    finally:
        runner.stop()


def _long_job(jobs: Jobs, run_file) -> JobRecord:
    upload = jobs.store.temp_file(".h5")
    upload.write_bytes(run_file.read_bytes())
    dataset = jobs.store.add_dataset(upload)[0].id
    return jobs.submit("train", spec(datasets=[dataset], epochs=500, window=8, channels=["elevation", "a", "b"]))


def _worker_pid(job_id: str) -> int | None:
    for entry in Path("/proc").iterdir():
        if entry.name.isdigit():
            try:
                cmdline = (entry / "cmdline").read_bytes()
            except OSError:
                continue
            if b"app.worker" in cmdline and job_id.encode() in cmdline:
                return int(entry.name)
    return None


def _first_epoch(jobs: Jobs, job_id: str, timeout_s: float = 120.0) -> None:
    """Until the job's worker reported an epoch: at once an error where the job ended first (its
    record says why), and past ``timeout_s`` scaled by the load per core (a hang guard)."""
    deadline = time.monotonic() + loaded_limit(timeout_s)
    while not ((job := jobs.get(job_id)).progress or {}).get("epoch"):
        assert job.state in ("queued", "running") and time.monotonic() < deadline, job
        time.sleep(0.1)


def test_a_worker_that_dies_fails_its_job_with_the_reason(jobs, sim_run_files):
    runner = JobRunner(jobs.store, poll_s=0.05)
    runner.start()
    try:
        job = _long_job(jobs, sim_run_files["scarab2"][0])
        runner.wake()
        _first_epoch(jobs, job.id)
        os.kill(_worker_pid(job.id), signal.SIGKILL)
        failed = wait_state(jobs, job.id, {"failed"})
        assert "worker exited with status -9" in failed.error
    finally:
        runner.stop()


def test_orderly_stop_puts_the_running_job_back_in_the_queue(jobs, sim_run_files):
    runner = JobRunner(jobs.store, poll_s=0.05)
    runner.start()
    job = _long_job(jobs, sim_run_files["scarab2"][0])
    runner.wake()
    _first_epoch(jobs, job.id)
    runner.stop()
    stopped = jobs.get(job.id)
    assert stopped.state == "queued" and _worker_pid(job.id) is None
    assert jobs.events(job.id)[-1].data["reason"] == "the service stopped while the job ran"


def test_a_job_is_a_typed_record_whose_json_is_the_resource(jobs):
    job = jobs.submit("train", spec(seed=3))
    assert isinstance(job, JobRecord) and job.kind == "train" and job.spec == spec(seed=3)
    data = job.to_dict()
    assert data["spec"] == spec(seed=3).to_dict() and data["progress"] is None and data["cancel_requested"] is False
    assert list(data)[:3] == ["id", "kind", "state"] and set(data) == {f for f in JobRecord.__dataclass_fields__}


# a job whose inputs are bad, run by a fresh worker that reports what it imported when it ends
_WORKER_IMPORTS = """
import atexit, sys
import app.worker
atexit.register(lambda: print(sorted(m for m in ("torch", "costmodel.learn.training") if m in sys.modules)))
sys.exit(app.worker.main(sys.argv[1:]))
"""


@pytest.mark.parametrize("kind, extra, error", [
    ("train", {}, "no dataset"),                                  # its run file gone
    ("transfer", {"teacher": "gone@1"}, "no model"),              # its teacher gone
    ("train", {"channels": ["elevation", "no_such_layer"]}, "map has no layer 'no_such_layer' (layers: elevation, a, b)"),
])
def test_a_job_whose_inputs_are_bad_fails_before_the_training_stack_is_imported(jobs, sim_run_files, kind, extra, error):
    if "channels" in extra:  # a stored run without that layer
        upload = jobs.store.temp_file(".h5")
        upload.write_bytes(sim_run_files["scarab2"][0].read_bytes())
        extra = {**extra, "datasets": [jobs.store.add_dataset(upload)[0].id]}
    job = jobs.submit(kind, spec(**extra))
    jobs.claim_next()
    done = subprocess.run([sys.executable, "-c", _WORKER_IMPORTS, "--data-dir", str(jobs.store.root), "--job", job.id,
                           "--attempt", "1", "--parent", str(os.getpid())], capture_output=True, text=True,
                          timeout=loaded_limit(60.0), check=True)
    failed = jobs.get(job.id)
    assert failed.state == "failed" and failed.error.startswith(error), failed.error
    assert done.stdout.strip().splitlines()[-1] == "[]"
