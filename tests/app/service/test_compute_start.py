"""The compute workers' start (app/service/compute.py ``Compute.start``): a pool that broke while
its workers warmed up (a worker's initializer failed, or a worker was killed) is replaced and
warmed again, and a start that cannot succeed says so, instead of leaving the service without
workers until its first request finds none."""

from __future__ import annotations

import logging
import os
from pathlib import Path

import pytest

from app.service.compute import START_TRIES, Compute
from app.service.core import Core
from app.service.scoring import Scorer
from app.service.settings import Settings
from app.service.work import WorkPool
from app.store import Store
from tests.testkit.processes import alive
from tests.testkit.timing import loaded_limit


def compute_for(workers_dir: Path, service_dir: Path) -> Compute:
    """Two compute workers whose stores open ``workers_dir`` (the service's own at ``service_dir``)."""
    store = Store(service_dir)
    core = Core(Settings.from_env(data_dir=workers_dir, seed=False), store, Scorer(store))
    return Compute(core, WorkPool("work", 1, 1, 1), processes=2, queue=2, retry_after_s=1)


class OnWarning(logging.Handler):
    """Calls ``then()`` at each warning of the service's logger (in the thread that logs it)."""

    def __init__(self, then) -> None:
        super().__init__(logging.WARNING)
        self.then = then
        self.messages: list[str] = []

    def emit(self, record: logging.LogRecord) -> None:
        self.messages.append(record.getMessage())
        self.then()


@pytest.fixture
def on_warning():
    logger = logging.getLogger("terrex.service")
    handlers: list[OnWarning] = []

    def attach(then) -> OnWarning:
        handlers.append(OnWarning(then))
        logger.addHandler(handlers[-1])
        return handlers[-1]

    yield attach
    for handler in handlers:
        logger.removeHandler(handler)


def worker_pids(compute: Compute) -> list[int]:
    assert compute.pool is not None
    return [compute.pool.submit(os.getpid)[0].result(timeout=loaded_limit(120)) for _ in range(4)]


def test_a_pool_that_broke_while_warming_up_is_replaced(tmp_path, on_warning):
    blocked = tmp_path / "workers"
    blocked.write_text("a file where the workers' data folder should be")  # each worker's Store fails
    compute = compute_for(blocked, tmp_path / "service")
    warnings = on_warning(blocked.unlink)  # the first failed try frees the path for the second
    try:
        compute.start()
        assert len(warnings.messages) == 1 and "try 1 of" in warnings.messages[0]
        assert blocked.is_dir()  # the second try's workers opened their store there
        pids = worker_pids(compute)
        assert all(alive(pid) for pid in pids)
    finally:
        compute.shutdown()


def test_a_start_that_cannot_succeed_says_so(tmp_path, on_warning):
    blocked = tmp_path / "workers"
    blocked.write_text("a file where the workers' data folder should be")
    compute = compute_for(blocked, tmp_path / "service")
    warnings = on_warning(lambda: None)
    try:
        with pytest.raises(RuntimeError, match=f"did not start in {START_TRIES} tries"):
            compute.start()
        assert len(warnings.messages) == START_TRIES
    finally:
        compute.shutdown()
