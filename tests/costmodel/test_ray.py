"""Trainings on Ray (issue 18): a smoke protocol bit for bit the process pool's, a worker killed
mid-training (retried, or a clear error with the cache intact), Ctrl-C, auto's candidates as
parallel tasks, bad addresses and a cluster without terrex. One local Ray instance with 2 CPUs
for the module; the job backend's tests (through a real service) are at the end of this module."""

from __future__ import annotations

import functools
import json
import os
import shutil
import signal
import subprocess
import sys
import threading
import time
from dataclasses import replace
from pathlib import Path

import pytest

ray = pytest.importorskip("ray", reason="Ray is not installed (pip install -e '.[ray]'): its tests skip")
pytestmark = pytest.mark.ray  # all of them, the bad-address ones too: they start `terrex` clients of Ray

import costmodel  # noqa: E402 - after the Ray import skip
from app.cli.main import main  # noqa: E402 - after the Ray import skip
from costmodel import write_run  # noqa: E402 - after the Ray import skip
from costmodel.core.errors import TerrexError  # noqa: E402 - after the Ray import skip
from costmodel.experiments.experiment import pools_of  # noqa: E402 - after the Ray import skip
from costmodel.experiments.training_plan import Task, plan_trainings  # noqa: E402 - after the Ray import skip
from costmodel.experiments.protocols import get_protocol  # noqa: E402 - after the Ray import skip
from costmodel.experiments.ray_executor import RayExecutor  # noqa: E402 - after the Ray import skip
from costmodel.experiments.runner import run_tasks  # noqa: E402 - after the Ray import skip
from costmodel.experiments.scenarios import draw_scenarios  # noqa: E402 - after the Ray import skip
from costmodel.experiments.tasks import RESULT_FILE, make_spec, model_dir, task_key  # noqa: E402 - after the Ray import skip
from costmodel.learn.ray_support import connect, local_system_config, parallel_trainings  # noqa: E402 - after the Ray import skip
from tests.testkit.synthetic import synthetic_run  # noqa: E402 - after the Ray import skip
from tests.testkit.ray_start import start_local_ray  # noqa: E402 - after the Ray import skip
from tests.testkit.processes import state  # noqa: E402 - after the Ray import skip
from tests.testkit.waiting import wait_until  # noqa: E402 - after the Ray import skip
from tests.testkit.timing import loaded_limit  # noqa: E402 - after the Ray import skip

REPO = Path(__file__).resolve().parents[2]
TERREX = Path(sys.executable).with_name("terrex")


@pytest.fixture(scope="module")
def ray_address():
    """One local Ray instance (2 CPUs, no dashboard) for the module; its GCS address. Its task
    workers at this process's priority, as ``connect("local")`` starts them (Ray's default
    lowers it by 15: beside two busy loops a task got ~3 % of a core). Started again where Ray's
    fixed 30 s wait for its raylet ran out, what the failed start left ended first
    (``tests.testkit.ray_start``: at a load of ~20 every Ray test had errored in set-up, round 9)."""
    address = start_local_ray(num_cpus=2, include_dashboard=False, object_store_memory=256 << 20,
                              logging_level="WARNING", _system_config=local_system_config())
    own_raylets()                       # found now, from the driver's thread, before any killer runs
    yield address
    ray.shutdown()
    own_raylets.cache_clear()


@pytest.fixture(scope="module")
def session(ray_address):
    """The module's Ray instance as a session (probed once: a probe after the Ctrl-C test's
    killed workers waited for a new worker's start)."""
    with connect(ray_address) as session:  # this process is connected already: no new connection
        yield session


def command_lines() -> dict[int, list[str]]:
    """The command line of every process on the machine, by pid."""
    found = {}
    for entry in Path("/proc").iterdir():
        if entry.name.isdigit():
            try:
                found[int(entry.name)] = (entry / "cmdline").read_bytes().decode(errors="replace").split("\0")
            except OSError:
                continue                           # gone meanwhile
    return found


@functools.lru_cache(maxsize=1)
def own_raylets() -> frozenset[int]:
    """The raylet processes of this module's Ray instance: those started with a raylet socket
    that Ray reports for one of its nodes (``ray.nodes()``; each session has its own), so that
    the workers of another Ray instance on the machine (another run, another helper) are not ours."""
    sockets = {f"--raylet_socket_name={node['RayletSocketName']}" for node in ray.nodes() if node["Alive"]}
    raylets = frozenset(pid for pid, args in command_lines().items() if sockets & set(args))
    assert raylets, f"no raylet process started with {sorted(sockets)}"
    return raylets


def children(pid: int) -> list[int]:
    """The child processes of ``pid`` (Linux: ``/proc/PID/task/*/children``; none once it is gone)."""
    try:
        return [int(child) for task in Path(f"/proc/{pid}/task").iterdir()
                for child in (task / "children").read_text().split()]
    except OSError:
        return []


def ray_task_pids(prefix: str) -> dict[int, str]:
    """Workers of this module's Ray instance (children of its raylets) running a task whose name
    starts with ``prefix`` (their process title is ``ray::<task name>``), with the task name.
    Only the raylets' children are read: the waits and killers below call this every 50 ms, and
    a scan of every process's command line cost ~3-4 ms of CPU each time."""
    found = {}
    for pid in (child for raylet in own_raylets() for child in children(raylet)):
        try:
            title = Path(f"/proc/{pid}/cmdline").read_bytes().decode(errors="replace").split("\0")[0]
        except OSError:
            continue                               # gone meanwhile
        if title.startswith(f"ray::{prefix}"):
            found[pid] = title[len("ray::"):]
    return found


def worker_states(prefix: str) -> dict[int, tuple[str, tuple[str, float] | None]]:
    """pid → (task name, (process state, CPU-seconds)) of this module's workers running a task
    named ``prefix``... (None: gone meanwhile)."""
    return {pid: (name, state(pid)) for pid, name in ray_task_pids(prefix).items()}


class Killer(threading.Thread):
    """Kills (SIGKILL) the worker of the first task named ``prefix``... that is still running it
    ``after_s`` later; ``when`` (optional) must hold first. ``killed``: the task names."""

    def __init__(self, prefix: str, *, times: int = 1, after_s: float = 0.3, when=lambda: True) -> None:
        super().__init__(daemon=True)
        self.prefix, self.times, self.after_s, self.when = prefix, times, after_s, when
        self.killed: list[str] = []
        self.stop = threading.Event()

    def run(self) -> None:
        while len(self.killed) < self.times and not self.stop.is_set():
            seen = ray_task_pids(self.prefix) if self.when() else {}
            if seen:
                time.sleep(self.after_s)
                still = ray_task_pids(self.prefix)
                for pid, name in seen.items():
                    if still.get(pid) == name:
                        os.kill(pid, signal.SIGKILL)
                        self.killed.append(name)
                        break
            time.sleep(0.05)


def files_of(cache: Path, key: str) -> tuple[bytes, dict]:
    folder = model_dir(cache, key)
    result = json.loads((folder / RESULT_FILE).read_text())
    return (folder / "model.safetensors").read_bytes(), {k: v for k, v in result.items() if k != "seconds"}


def with_deps(tasks: dict[str, Task], keys: list[str]) -> dict[str, Task]:
    chosen: dict[str, Task] = {}
    for key in keys:
        for needed in (*tasks[key].deps, key):
            chosen[needed] = tasks[needed]
    return chosen


def test_smoke_protocol_on_ray_equals_the_process_pool_bit_for_bit_with_a_worker_killed(ray_address, tmp_path, capsys):
    ray_cache, pool_cache = tmp_path / "ray-cache", tmp_path / "pool-cache"
    killer = Killer("terrex-train-")
    killer.start()
    # the first of the smoke protocol's scenarios (its 18 trainings of 36): every kind of training
    # is in each scenario, and the equality below is per training. The module's first test: its
    # first tasks run on fresh workers, which import torch and the task's modules first (seconds
    # even on an idle machine), so the killer finds a training still running 0.3 s after it started
    args = ["experiment", "table2", "--smoke", "--scenarios", "1", "--json", "--ray", "--cache", str(ray_cache),
            "--out", str(tmp_path / "out")]
    assert main(args) == 0
    killer.stop.set()
    captured = capsys.readouterr()
    line = json.loads(captured.out.strip().splitlines()[-1])
    assert "table2 trainings" in captured.err and "18/18" in captured.err       # the bar, by task completions
    assert killer.killed, "no training task was seen running"                    # Ray ran that task again
    assert "--ray local" in (tmp_path / "out" / "TABLE.md").read_text()

    # The driver wrote every training into its cache, the killed one too.
    protocol = replace(get_protocol("table2", preset="smoke"), scenarios=1)
    tasks, _ = plan_trainings(protocol, draw_scenarios(protocol, pools_of(protocol, ray_cache, REPO)), ray_cache)
    assert all((model_dir(ray_cache, key) / RESULT_FILE).is_file() for key in tasks)
    killed = killer.killed[0].removeprefix("terrex-train-")

    # The same trainings through the process pool, in a cache of their own: the killed one and
    # one of each kind (direct, T0, T4, T8 on all runs and on a fold), with their teachers.
    kinds = {}
    for key in sorted(tasks):
        kinds.setdefault((tasks[key].spec["variant"], tasks[key].spec["mode"]), key)
    chosen = with_deps(tasks, [killed, *kinds.values()])
    # (the simulated pool is copied: an input, the same file either way; no trained model is)
    shutil.copytree(ray_cache / "pools", pool_cache / "pools")
    pool_tasks, _ = plan_trainings(protocol, draw_scenarios(protocol, pools_of(protocol, pool_cache, REPO)), pool_cache)
    assert pool_tasks.keys() == tasks.keys()                                       # same specs, same keys
    pooled = run_tasks({key: pool_tasks[key] for key in chosen}, pool_cache, workers=2, show=False)
    assert len(pooled) == len(chosen) >= 9
    for key in chosen:
        assert files_of(ray_cache, key) == files_of(pool_cache, key), key        # weights and test scores
    assert line["rmse"]["direct"][0] > 0


def direct_tasks(cache: Path, epochs: list[int]) -> dict[str, Task]:
    """Direct trainings on two synthetic runs written into ``cache`` (one per entry of ``epochs``)."""
    paths = [write_run(cache / "pools" / "synthetic" / f"run_{i}.h5", synthetic_run(i)) for i in range(3)]
    runs = [str(p.relative_to(cache)) for p in paths]
    tasks = {}
    for epochs_ in epochs:
        spec = make_spec(variant="direct", mode="all", model={"robot": "scarab2", "cost": "velocity",
                                                               "channels": ["elevation", "a", "b"], "window": 8},
                         runs=runs[:2], test=runs[2:], epochs=epochs_, seed=0,
                         recipe={"patience": None}, teacher=None)    # all epochs: a training of known length
        tasks[task_key(spec)] = Task(task_key(spec), spec, (), float(epochs_))
    return tasks


def test_a_worker_killed_without_retries_is_a_clear_error_and_the_cache_keeps_what_finished(session, tmp_path):
    cache = tmp_path / "cache"
    tasks = direct_tasks(cache, [3, 400])
    short, long = sorted(tasks, key=lambda key: tasks[key].spec["epochs"])
    killer = Killer(f"terrex-train-{long}", after_s=0.2,
                    when=lambda: (model_dir(cache, short) / RESULT_FILE).is_file())
    killer.start()
    executor = RayExecutor(session, max_retries=0)
    with pytest.raises(TerrexError, match=f"training {long}: the Ray worker running it died, 1 tries in all"):
        run_tasks(tasks, cache, executor=executor, show=False)
    killer.stop.set()
    with pytest.raises(RuntimeError, match="after shutdown"):                     # one run per executor, as a pool
        executor.submit(None, tasks[short].spec, short, str(cache))
    assert killer.killed == [f"terrex-train-{long}"]
    assert (model_dir(cache, short) / "model.safetensors").is_file()             # finished: in the cache whole
    assert not model_dir(cache, long).exists()                                    # killed: not at all


def test_ctrl_c_cancels_the_outstanding_tasks(session, tmp_path):
    cache = tmp_path / "cache"
    tasks = direct_tasks(cache, [2000, 2001, 2002])
    names = {f"terrex-train-{key}" for key in tasks}

    def running() -> set[str]:
        """This test's tasks that a worker runs now (a process title may carry more after the name)."""
        titles = ray_task_pids("terrex-train-").values()
        return {name for name in names if any(title.startswith(name) for title in titles)}
    main_thread = threading.main_thread().ident
    inside = threading.Event()
    interrupted = threading.Event()

    def interrupt() -> None:
        """Ctrl-C once this test's tasks run (not a stale worker's: matched by task name), sent
        to the main thread itself so that its blocking wait is interrupted at once."""
        # no deadline of its own but the test's hang guard: on a loaded machine Ray can take many
        # minutes to start the tasks' workers, and giving up here would let 2000 epochs run
        while not (running() or not inside.is_set()):
            time.sleep(0.05)
        if inside.is_set():
            interrupted.set()
            signal.pthread_kill(main_thread, signal.SIGINT)

    # Ctrl-C raises KeyboardInterrupt here whatever this process inherited (a suite started in
    # the background by a non-interactive shell ignores SIGINT: the signal would be lost)
    inherited = signal.signal(signal.SIGINT, signal.default_int_handler)
    inside.set()                                     # before the thread looks: no signal outside run_tasks
    threading.Thread(target=interrupt, daemon=True).start()
    try:
        with pytest.raises(KeyboardInterrupt):
            try:
                run_tasks(tasks, cache, executor=RayExecutor(session), show=False)
            finally:
                inside.clear()
    finally:
        signal.signal(signal.SIGINT, inherited)
    assert interrupted.is_set()
    # cancelled, not finished (no result below); a hang guard, scaled by the load per core as the
    # suite's others: 60 s ran out once at load ~17-20 (round 9), while at load 11 the workers were
    # gone within a second of the cancel in 4 runs (docs/testing.md); if they never stop, it says
    # which still run and how
    wait_until(lambda: not running(), loaded_limit(60), "the cancelled tasks' workers to stop",
               describe=lambda: worker_states("terrex-train-"))
    assert not any((model_dir(cache, key) / RESULT_FILE).exists() for key in tasks)


def test_task_workers_run_at_the_priority_of_the_process_that_started_ray(session):
    # Ray's default nice(15) for its workers left a task ~3 % of a core beside two busy loops
    @ray.remote(num_cpus=1)
    def niceness() -> int:
        return os.nice(0)

    assert ray.get([niceness.remote() for _ in range(2)]) == [os.nice(0)] * 2


def test_auto_candidates_as_parallel_tasks_give_the_same_model(session):
    runs = [synthetic_run(seed, poses=200) for seed in (11, 12)]
    teacher = costmodel.train(runs[:1], robot="scarab2", cost="slope", epochs=1, seed=0)
    options = {"robot": "scarab2", "cost": "velocity", "frozen": "auto", "epochs": 2, "seed": 1}
    sequential = costmodel.transfer(teacher, runs, **options)
    seen: list[dict] = []
    with parallel_trainings():
        parallel = costmodel.transfer(teacher, runs, progress=seen.append, **options)
    assert parallel.card["lineage"] == sequential.card["lineage"]
    for name, value in sequential.network.state_dict().items():
        assert (parallel.network.state_dict()[name] == value).all(), name
    # one progress entry per finished candidate (fold 0's is the model returned): a growing count
    # over fold 0's four and, unless fold 0's screen stopped it, direct and the best transfer on fold 1
    trained = 4 if parallel.card["lineage"]["auto"]["screened_out"] else 6
    stages = [entry["stage"] for entry in seen]
    assert len(set(stages)) == len(stages) == trained
    assert [entry["epoch"] for entry in seen] == sorted(entry["epoch"] for entry in seen)
    assert seen[-1]["epoch"] == trained * 2 and seen[-1]["epochs"] == 6 * 2


def terrex(args: list[str], *, cwd: Path, env: dict | None = None) -> subprocess.Popen:
    """``terrex ARGS`` in a child process (not connected to this module's Ray instance)."""
    return subprocess.Popen([str(TERREX), *args], cwd=cwd, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                            env={**os.environ, **(env or {})}, stdin=subprocess.DEVNULL)


def free_port() -> int:
    import socket

    with socket.socket() as sock:
        sock.bind(("127.0.0.1", 0))
        return sock.getsockname()[1]


def test_bad_and_unreachable_addresses_are_one_line_errors_in_bounded_time(tmp_path, capsys):
    port = free_port()
    experiment = ["experiment", "table2", "--quick", "--cache", str(tmp_path / "c"), "--out", str(tmp_path / "o")]
    cases = {f"no Ray cluster at 127.0.0.1:{port}: cannot connect": [*experiment, "--ray", f"127.0.0.1:{port}"],
             f"no Ray cluster at ray://127.0.0.1:{port}: cannot connect": [*experiment, "--ray", f"ray://127.0.0.1:{port}"],
             f"no Ray cluster at 127.0.0.1:{port}": ["serve", "--jobs", f"ray:127.0.0.1:{port}",
                                                     "--data-dir", str(tmp_path / "d")]}
    # bounded: not the minutes ray.init retries an address for; 60 s on an idle machine, scaled
    # by the load per core where other processes keep the cores busy (each child starts Python)
    bound_s = loaded_limit(60)
    started = time.monotonic()
    children = {message: terrex(args, cwd=tmp_path) for message, args in cases.items()}  # at once: each is seconds
    for message, child in children.items():
        _, err = child.communicate(timeout=bound_s)
        assert child.returncode == 1 and err.startswith("terrex: error: ") and message in err, err
        assert len(err.strip().splitlines()) == 1
    assert time.monotonic() - started < bound_s
    # refused before any connection is tried: here, in this process (a child costs ~5 CPU-s of imports)
    capsys.readouterr()
    assert main([*experiment, "--ray", "head-without-port"]) == 1
    err = capsys.readouterr().err
    assert err.startswith("terrex: error: ") and "'head-without-port' is not a Ray address" in err, err
    assert len(err.strip().splitlines()) == 1
    assert main(["serve", "--jobs", "slurm", "--data-dir", str(tmp_path / "d")]) == 1


def test_a_cluster_whose_python_has_no_terrex_is_refused(ray_address, tmp_path):
    # A Python with Ray, torch and numpy but not terrex: a bare venv that sees this venv's
    # site-packages as a plain folder (so the editable install's hook is not loaded), used for
    # every worker of the job (the way Ray's job submission sets a job's runtime environment).
    bare = tmp_path / "bare"
    subprocess.run([sys.executable, "-m", "venv", "--without-pip", str(bare)], check=True)
    import site

    (bare / "lib" / f"python{sys.version_info[0]}.{sys.version_info[1]}" / "site-packages" / "deps.pth").write_text(
        site.getsitepackages()[0] + "\n")
    # (no PYTHONPATH in the job's workers either: a suite run with the tree on it, as an A/B of two
    # trees runs, would give the bare Python terrex, and the child would train the whole protocol)
    runtime_env = {"py_executable": str(bare / "bin" / "python"), "env_vars": {"PYTHONPATH": ""}}
    env = {"RAY_JOB_CONFIG_JSON_ENV_VAR": json.dumps({"runtime_env": runtime_env})}
    child = terrex(["experiment", "table2", "--quick", "--ray", ray_address, "--cache", str(tmp_path / "c"),
                    "--out", str(tmp_path / "o")], cwd=tmp_path, env=env)
    _, err = child.communicate(timeout=loaded_limit(120))  # a hang guard
    assert child.returncode == 1 and f"the Ray cluster at {ray_address} cannot import terrex" in err, err
    assert "No module named 'costmodel'" in err and "install terrex" in err
    assert not (tmp_path / "c").exists()                                          # refused before any work


# --- jobs on Ray: terrex serve --jobs ray:ADDRESS --------------------------------------------

from tests.testkit.service import (Server, first_epoch, sse_events, upload_model, upload_runs,  # noqa: E402 - after the module's Ray skip
                                   wait_for_job, wait_for_job_to)


@pytest.fixture(scope="module")
def ray_server(ray_address, tmp_path_factory):
    """A service whose train and transfer jobs run on the module's Ray instance (one retry)."""
    server = Server(tmp_path_factory.mktemp("ray-jobs") / "data",
                    env={"TERREX_JOBS": f"ray:{ray_address}", "TERREX_RAY_MAX_RETRIES": "1"}).start()
    yield server
    server.stop()


def trained_an_epoch(client, location: str) -> dict:
    """The job once its task reported an epoch (its state: a job that failed meanwhile says why)."""
    return wait_for_job_to(client, location, first_epoch, "an epoch")


def job_task_pids(job_id: str) -> list[int]:
    return list(ray_task_pids(f"terrex-job-{job_id}"))


def test_train_job_on_ray_reports_epochs_and_registers_the_model(ray_server, sim_run_files):
    with ray_server.client() as client:
        datasets = upload_runs(client, sim_run_files["scarab2"])
        response = client.post("/v1/jobs", json={"kind": "train", "robot": "scarab2", "datasets": datasets[:1],
                                                 "val_datasets": datasets[1:], "epochs": 2, "alias": "candidate"})
        assert response.status_code == 202, response.text
        events = sse_events(client, f"{response.headers['location']}/events")
        progress = [data for kind, data in events if kind == "progress"]
        assert progress[0]["stage"] == "started" and progress[0]["host"]          # the task said where it runs
        assert [p["epoch"] for p in progress if "epoch" in p] == [1, 2] and all(
            p["val_rmse"] > 0 for p in progress if "epoch" in p)
        job = events[-1][1]
        assert job["state"] == "succeeded" and job["result"]["model"] == "scarab2@1", job
        assert client.get("/v1/models/scarab2/versions/candidate").json()["version"] == 1
        card = client.get("/v1/models/scarab2/versions/1/card").json()
        assert card["training"]["epochs"] == 2 and len(card["datasets"]) == 2


def test_transfer_job_on_ray_trains_auto_candidates_as_tasks(ray_server, sim_run_files, model_dirs):
    with ray_server.client() as client:
        assert upload_model(client, "spot-teacher", model_dirs["spot"]).status_code == 201
        datasets = upload_runs(client, sim_run_files["scarab2"])
        response = client.post("/v1/jobs", json={"kind": "transfer", "robot": "scarab2", "datasets": datasets,
                                                 "teacher": "spot-teacher", "frozen": "auto", "epochs": 2,
                                                 "name": "scarab2-from-spot"})
        events = sse_events(client, f"{response.headers['location']}/events")
        job = events[-1][1]
        assert job["state"] == "succeeded", job
        card = client.get("/v1/models/scarab2-from-spot/versions/1/card").json()
        auto = card["lineage"]["auto"]
        assert auto["choice"] in ("direct", "t0", "t4", "t8")
        # fold 0's four candidates, then (unless its screen stopped) direct and its best transfer on fold 1
        further = set() if auto["screened_out"] else {"fold1:direct", f"fold1:{auto['best_transfer']}"}
        stages = [data["stage"] for kind, data in events if kind == "progress" and "epoch" in data]
        assert set(stages) == {f"fold0:{v}" for v in ("direct", "t0", "t4", "t8")} | further
        epochs = [data["epoch"] for kind, data in events if kind == "progress" and "epoch" in data]
        assert epochs == sorted(epochs) and epochs[-1] == (4 + len(further)) * 2


def test_cancel_of_a_job_on_ray_stops_its_task(ray_server, sim_run_files):
    with ray_server.client() as client:
        datasets = upload_runs(client, sim_run_files["scarab2"])
        location = client.post("/v1/jobs", json={"kind": "train", "robot": "scarab2", "datasets": datasets,
                                                 "epochs": 500}).headers["location"]
        job_id = location.rsplit("/", 1)[1]
        trained_an_epoch(client, location)
        assert job_task_pids(job_id)
        assert client.post(f"{location}/cancel").status_code == 202
        job = wait_for_job(client, location, 60)
        assert job["state"] == "cancelled" and job["progress"]["epoch"] < 500
        wait_until(lambda: not job_task_pids(job_id), loaded_limit(30), "the task's worker to stop")


# The killed jobs' length: a kill comes once the test has seen the job's first epoch (the runner's
# 0.2 s tick, then the test's 0.1 s poll), and the job must still be running then, or it is not
# the behaviour under test (the tests say so: their states and attempts would differ). 11 epochs
# of margin (~0.24 s each on an idle machine, slowed by load as the tick and poll are) against
# ~0.3 s of latency; each later attempt runs them all, so fewer is cheaper (40 until round 15).
KILLED_JOB_EPOCHS = 12


def kill_job_worker(job_id: str) -> None:
    pids = wait_until(lambda: job_task_pids(job_id), loaded_limit(60), "the job's task")
    os.kill(pids[0], signal.SIGKILL)


def test_a_killed_worker_is_retried_then_the_job_fails_saying_why(ray_server, sim_run_files):
    with ray_server.client() as client:
        datasets = upload_runs(client, sim_run_files["scarab2"])
        body = {"kind": "train", "robot": "scarab2", "datasets": datasets[:1], "epochs": KILLED_JOB_EPOCHS}
        # killed once: Ray runs the task again (TERREX_RAY_MAX_RETRIES=1), the job succeeds
        location = client.post("/v1/jobs", json=body).headers["location"]
        job_id = location.rsplit("/", 1)[1]
        trained_an_epoch(client, location)
        kill_job_worker(job_id)
        job = wait_for_job(client, location, 300)
        assert job["state"] == "succeeded" and job["attempt"] == 1, job
        starts = [data for kind, data in sse_events(client, f"{location}/events")
                  if kind == "progress" and data.get("stage") == "started"]
        assert len(starts) == 2
        # killed twice: no retry left, the job fails with the reason, nothing registered
        location = client.post("/v1/jobs", json={**body, "name": "never"}).headers["location"]
        job_id = location.rsplit("/", 1)[1]
        for _ in range(2):
            trained_an_epoch(client, location)
            kill_job_worker(job_id)
            wait_until(lambda: not job_task_pids(job_id), loaded_limit(30), "the killed worker to go")
            client.get(location)
        job = wait_for_job(client, location, 120)
        assert job["state"] == "failed" and "the Ray worker running it died, 2 tries in all" in job["error"], job
        assert client.get("/v1/models/never").status_code == 404


def test_service_killed_during_a_ray_job_requeues_it_on_restart(ray_server, sim_run_files):
    with ray_server.client() as client:
        datasets = upload_runs(client, sim_run_files["scarab2"])
        location = client.post("/v1/jobs", json={"kind": "train", "robot": "scarab2", "datasets": datasets[:1],
                                                 "epochs": KILLED_JOB_EPOCHS, "name": "restarted"}).headers["location"]
        job_id = location.rsplit("/", 1)[1]
        trained_an_epoch(client, location)
    ray_server.kill()
    wait_until(lambda: not job_task_pids(job_id), loaded_limit(60), "Ray to end the task of the dead service")
    ray_server.start()
    with ray_server.client() as client:
        job = wait_for_job(client, location, 300)
        assert job["state"] == "succeeded" and job["attempt"] == 2, job
        states = [data.get("state") for kind, data in sse_events(client, f"{location}/events") if kind == "state"]
        assert states[:4] == ["queued", "running", "queued", "running"] and states[-1] == "succeeded"
        assert client.get("/v1/models/restarted").json()["latest"] == 1
