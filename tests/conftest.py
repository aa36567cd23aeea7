"""The suite's tiers, its leftover-process check, and the fixtures every test module may use.

Tiers (markers registered in pyproject.toml, derived here so that new tests are marked without
edits): a test is marked ``server``, ``browser``, ``ray``, ``training``, ``pool`` or
``subprocess`` when it, any fixture it uses or any helper of the tests they call names what
starts that kind of thing — ``Server`` (a real ``terrex serve``), ``Browser`` (a headless
Chromium), ``ray``, the training entry points, a ``workers=`` pool, a child process.
``make check`` runs the tests that are none of these (the fast tier); ``make test`` runs them all.

No leftovers: every process started while the suite runs inherits ``TERREX_TEST_RUN``; when
the session ends, any such process still alive (after a grace period for orderly shutdowns)
fails the run, is listed with the test that was running when it started, and is killed.
"""

from __future__ import annotations

import inspect
import json
import os
import signal
import time
from collections.abc import Iterator
from pathlib import Path
from types import CodeType, ModuleType

import pytest

from tests.testkit.once import made_once
from tests.testkit.processes import alive, parent, tree_cpu_seconds
from tests.testkit.timing import load_per_core

RUN_MARK = "TERREX_TEST_RUN"
# Deadlines of the product that a loaded machine can outlast without anything being wrong: a
# Ray probe task (its worker process starts first) within 5 minutes instead of 1. Set before
# any test module imports costmodel (read at import), inherited by servers and CLI children.
os.environ.setdefault("TERREX_RAY_CONNECT_TIMEOUT", "300")
# One OpenMP thread per process (torch's intra-op pool, OpenBLAS) where the cores are busy when
# the run starts: a second thread then spin-waits for a core at every barrier (a 3-epoch training
# 5.6 s with two threads against 0.8 s with one at load 11 on 2 cores), while on an idle machine
# two threads are quicker (the fast tier 35 s against 42 s). Set before torch is imported,
# inherited by every server, CLI child and worker; a value set from outside is kept, and a test
# that needs a thread count sets it (docs/testing.md).
# Under pytest-xdist (``-n N``) with a worker per core or more, the workers alone fill the cores.
XDIST_WORKERS = int(os.environ.get("PYTEST_XDIST_WORKER_COUNT", "1"))
if load_per_core() > 1 or XDIST_WORKERS >= (os.cpu_count() or 1):
    os.environ.setdefault("OMP_NUM_THREADS", "1")
TIMES = "TERREX_TEST_TIMES"  # a file to append each test phase's time to (tests/testkit/durations.py)
LEFTOVER_GRACE_S = 30.0  # Ray's and Chromium's processes end a few seconds after their shutdown

# tier → names whose use (in a test or in any fixture it needs) puts a test in that tier
TIER_NAMES = {
    "server": {"Server"},
    "browser": {"Browser"},
    "ray": {"ray", "ray_address", "RayExecutor", "parallel_trainings"},
    "training": {"train", "transfer", "train_ensemble", "run_tasks"},
    "pool": {"workers", "--workers", "processes", "ProcessPoolExecutor", "JobRunner"},
    "subprocess": {"subprocess", "Popen"},
}


# --- fixtures shared by the whole session (defined here only, so each is made once) ------------

SIM_SEED = 7


@pytest.fixture(scope="session")
def sim_run_files(tmp_path_factory) -> dict[str, list[Path]]:
    """Two simulated run files per demo robot (deterministic; made once per run: ``made_once``)."""

    def make(out: Path) -> dict[str, list[str]]:
        from costmodel import write_run
        from costmodel.sim import simulate_runs

        return {robot: [str(write_run(out / f"{robot}-{i}.h5", run)) for i, run in enumerate(simulate_runs(robot, 2, SIM_SEED))]
                for robot in ("scarab2", "spot")}

    made = made_once(tmp_path_factory, "runs", make)
    return {robot: [Path(path) for path in paths] for robot, paths in made.items()}


@pytest.fixture(scope="session")
def synthetic_run_folder(tmp_path_factory) -> tuple[Path, list[Path]]:
    """A folder of three synthetic scarab2-like run files (48² maps, 300 poses; read only)."""
    from costmodel.io.h5files import write_run
    from tests.testkit.synthetic import synthetic_run

    folder = tmp_path_factory.mktemp("synthetic-runs")
    return folder, [write_run(folder / f"run{seed}.h5", synthetic_run(seed, size=48, poses=300)) for seed in range(3)]


@pytest.fixture(scope="session")
def model_dirs(sim_run_files, tmp_path_factory) -> dict[str, Path]:
    """A small trained model per demo robot (1 epoch: the service tests need real artifacts,
    not good ones; made once per run: ``made_once``)."""

    def make(out: Path) -> dict[str, str]:
        from costmodel import get_robot, read_run, train

        dirs = {}
        for robot, paths in sim_run_files.items():
            runs = [read_run(p) for p in paths]
            # the thesis network: these tests read single-bin costmaps (scarab2's default is heading-aware:
            # tests/app/service/test_service_seed.py serves that one)
            model = train(runs[:1], robot=robot, cost=get_robot(robot).default_cost, epochs=1, val_runs=runs[1:],
                          architecture_id="terrex-cnn-v1")
            dirs[robot] = str(model.save(out / robot))
        return dirs

    return {robot: Path(path) for robot, path in made_once(tmp_path_factory, "models", make).items()}


@pytest.fixture(scope="session")
def shared_server(tmp_path_factory):
    """One ``terrex serve`` with the default settings and no models, for the modules whose tests
    only write under names of their own (maps, costmaps, their own model names) and never read
    a listing of what others stored: a server start costs about 3 s of CPU (tens of seconds on a
    loaded machine). A module that lists, counts, changes a built-in robot or needs other
    settings starts its own."""
    from tests.testkit.service import Server

    server = Server(tmp_path_factory.mktemp("shared") / "data").start()
    yield server
    server.stop()


@pytest.fixture()
def client(server):
    """An HTTP client of the module's ``server`` fixture."""
    with server.client() as client:
        yield client


# --- tiers --------------------------------------------------------------------------------------

def _code_names(code: CodeType) -> Iterator[str]:
    """Global and attribute names, keyword names and string constants a function's code (and the
    code of the functions and lambdas inside it) uses."""
    yield from code.co_names
    for const in code.co_consts:
        if isinstance(const, CodeType):
            yield from _code_names(const)
        elif isinstance(const, str):
            yield const
        elif isinstance(const, tuple):  # keyword names of a call
            yield from (c for c in const if isinstance(c, str))


def _names_used(item: pytest.Function) -> set[str]:
    """The names the test, its fixtures and the helper functions they call (functions of the
    test's module or of ``tests.testkit``, followed through each other) use."""
    functions = [item.obj]
    for name in item.fixturenames:
        for fixturedef in item._fixtureinfo.name2fixturedefs.get(name, ()):
            functions.append(fixturedef.func)
    names = set(item.fixturenames)
    seen: set[CodeType] = set()
    while functions:
        # a decorated helper (a @contextmanager's ``serving``, ``limited``): the function it wraps
        function = inspect.unwrap(functions.pop())
        code = getattr(function, "__code__", None)
        if code is None or code in seen:
            continue
        seen.add(code)
        used = set(_code_names(code))
        names |= used
        scope = getattr(function, "__globals__", {})
        # helpers it calls (by name, or as an attribute of a helper module): followed where
        # they are test code
        modules = [value for value in scope.values() if isinstance(value, ModuleType)
                   and value.__name__.startswith("tests.")]
        for name in used:
            for helper in (scope.get(name), *(getattr(module, name, None) for module in modules)):
                module = getattr(helper, "__module__", "") or ""
                if callable(helper) and (module == item.module.__name__ or module.startswith("tests.")):
                    functions.append(helper)
    return names


def pytest_collection_modifyitems(config: pytest.Config, items: list[pytest.Item]) -> None:
    for item in items:
        if not isinstance(item, pytest.Function):
            continue
        names = _names_used(item)
        for tier, triggers in TIER_NAMES.items():
            if names & triggers:
                item.add_marker(tier)


# --- where the time goes -----------------------------------------------------------------------

# this test process tree's CPU-seconds when the last phase ended (each phase begins as the one
# before it ends; the first, once the tests are collected)
_cpu_at_last_report = {"seconds": 0.0}


def pytest_collection_finish(session: pytest.Session) -> None:
    if os.environ.get(TIMES):
        _cpu_at_last_report["seconds"] = tree_cpu_seconds(os.getpid())


def pytest_runtest_logreport(report: pytest.TestReport) -> None:
    """With ``TERREX_TEST_TIMES=FILE``: one JSON line per test phase (set-up, call, teardown) as
    it ends, with the test's tiers, its wall seconds and the CPU-seconds this test process and
    the processes under it used meanwhile (servers, pools, Ray: ``tree_cpu_seconds``; on a
    loaded machine the figure to compare), so that a run stopped early still says where its
    time went."""
    path = os.environ.get(TIMES)
    # under xdist the worker that ran the test writes its line (its controller gets a copy: ``node``)
    if path and getattr(report, "node", None) is None:
        tiers = sorted((set(TIER_NAMES) | {"slow"}) & set(report.keywords))
        now = tree_cpu_seconds(os.getpid())
        cpu, _cpu_at_last_report["seconds"] = now - _cpu_at_last_report["seconds"], now
        line = {"test": report.nodeid, "when": report.when, "seconds": round(report.duration, 3),
                "cpu": round(cpu, 2), "outcome": report.outcome, "tiers": tiers,
                "worker": os.environ.get("PYTEST_XDIST_WORKER", "")}
        with open(path, "a") as out:
            out.write(json.dumps(line) + "\n")


# --- no leftovers -------------------------------------------------------------------------------

def pytest_configure(config: pytest.Config) -> None:
    # inherited by every process the suite starts (servers, their pools, Ray, Chromium...); an
    # xdist worker keeps its controller's, so that the controller's check at the end sees its processes
    if not hasattr(config, "workerinput"):
        os.environ[RUN_MARK] = f"{os.getpid()}-{time.time_ns()}"


# multiprocessing's resource tracker and forkserver (the training pools fork from it:
# costmodel/core/processes.py), which a process keeps for its lifetime
OWN_HELPERS = ("multiprocessing.resource_tracker", "multiprocessing.forkserver")


def _environ(pid: int) -> dict[str, str]:
    try:
        raw = Path(f"/proc/{pid}/environ").read_bytes()
    except OSError:
        return {}
    return dict(entry.split("=", 1) for entry in raw.decode(errors="replace").split("\0") if "=" in entry)


def started_by_this_run() -> dict[int, tuple[str, str]]:
    """Live processes other than this one started during this run: pid → (command line, the
    test that was running when it, or its first marked ancestor, started)."""
    mark = os.environ.get(RUN_MARK)
    if not mark or not Path("/proc").is_dir():
        return {}
    found = {}
    for entry in Path("/proc").iterdir():
        if not entry.name.isdigit() or int(entry.name) == os.getpid():
            continue
        environ = _environ(int(entry.name))
        if environ.get(RUN_MARK) == mark and alive(int(entry.name)):
            try:
                command = (entry / "cmdline").read_bytes().replace(b"\0", b" ").decode(errors="replace").strip()
            except OSError:
                continue
            if parent(int(entry.name)) == os.getpid() and any(helper in command for helper in OWN_HELPERS):
                continue  # this process's own multiprocessing helper: it ends when this process does
            found[int(entry.name)] = (command[:300], environ.get("PYTEST_CURRENT_TEST", "(no test running)"))
    return found


@pytest.hookimpl(trylast=True)
def pytest_sessionfinish(session: pytest.Session, exitstatus: int) -> None:
    if hasattr(session.config, "workerinput"):  # an xdist worker: its controller checks
        return
    deadline = time.monotonic() + LEFTOVER_GRACE_S
    leftovers = started_by_this_run()
    while leftovers and time.monotonic() < deadline:
        time.sleep(0.5)
        leftovers = started_by_this_run()
    if not leftovers:
        return
    reporter = session.config.pluginmanager.get_plugin("terminalreporter")
    lines = [f"{len(leftovers)} process(es) started by this test run are still alive "
             f"{LEFTOVER_GRACE_S:.0f} s after it ended (now killed):"]
    lines += [f"  pid {pid}: {command}  [started during: {test}]" for pid, (command, test) in sorted(leftovers.items())]
    for pid in leftovers:
        try:
            os.kill(pid, signal.SIGKILL)
        except OSError:
            pass
    if reporter is not None:
        reporter.write_sep("=", "leftover processes", red=True)
        for line in lines:
            reporter.write_line(line)
    else:
        print("\n".join(lines))
    session.exitstatus = pytest.ExitCode.TESTS_FAILED
