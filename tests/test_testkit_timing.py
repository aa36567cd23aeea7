"""The load-scaled time limits of tests (tests/testkit/timing.py): the load per core is the larger
of the last minute's load average and the processes runnable now, so a load that has just
started counts at once (issue 27: a timed bound failed beside two busy loops started with the
suite, before the load average had caught up)."""

import os
import subprocess
import sys

import pytest

from tests.testkit.durations import kind, summary
from tests.testkit.timing import load_per_core, loaded_limit, runnable_now
from tests.testkit.waiting import wait_until


def test_the_runnable_count_is_the_fourth_field_of_proc_loadavg():
    assert runnable_now("0.52 1.10 1.83 3/812 4242\n") == 3
    assert runnable_now("0.52 1.10 1.83 17/812 4242\n") == 17
    assert runnable_now("") == 0 and runnable_now("0.5 1.0 1.5 x/812 1") == 0


def test_the_load_per_core_is_the_larger_reading_and_never_below_one():
    # a load that has just started: the average still low, the runnable count already high
    assert load_per_core(load_average=0.6, runnable=5, cores=2) == 2.5
    # a load that has just ended: the average still counts it (a bound errs on the lenient side)
    assert load_per_core(load_average=6.0, runnable=1, cores=2) == 3.0
    assert load_per_core(load_average=0.1, runnable=1, cores=2) == 1.0


def test_this_machines_readings_count_this_process():
    if sys.platform != "linux":
        pytest.skip("/proc/loadavg is Linux's")
    assert runnable_now() >= 1  # the reading process is running
    assert loaded_limit(2.0) >= 2.0


def test_two_busy_loops_count_at_once():
    if sys.platform != "linux":
        pytest.skip("/proc/loadavg is Linux's")
    loops = [subprocess.Popen([sys.executable, "-c", "while True: pass"]) for _ in range(2)]
    try:
        # the two loops and this process runnable together: seen within seconds, where the
        # 1-minute average would take about a minute to reach 3
        wait_until(lambda: runnable_now() >= 3, 10.0, "the two busy loops in the runnable count")
        assert load_per_core(load_average=0.0, cores=2) >= 1.5
    finally:
        for loop in loops:
            loop.kill()
            loop.wait()


def test_the_suite_runs_torch_on_the_threads_it_was_told():
    # tests/conftest.py sets OMP_NUM_THREADS=1 before anything imports torch when the cores are
    # busy at the start (two threads per process spin-wait for busy cores: several times slower
    # under load); a value given from outside is kept
    import torch

    if "OMP_NUM_THREADS" not in os.environ:
        pytest.skip("an idle machine at the start: torch's own thread count")
    assert torch.get_num_threads() == int(os.environ["OMP_NUM_THREADS"])


def test_the_durations_summary_sums_per_kind_and_module():
    lines = [{"test": "tests/a.py::t1", "when": "setup", "seconds": 4.0, "cpu": 2.5, "outcome": "passed",
              "tiers": ["server"]},
             {"test": "tests/a.py::t1", "when": "call", "seconds": 1.0, "cpu": 0.75, "outcome": "passed",
              "tiers": ["server"]},
             {"test": "tests/a.py::t2", "when": "call", "seconds": 2.0, "outcome": "passed",
              "tiers": ["browser", "server"]},
             {"test": "tests/b.py::t3", "when": "call", "seconds": 0.5, "outcome": "passed", "tiers": []}]
    assert kind(["server", "browser"]) == "browser" and kind([]) == "fast"
    text = summary(lines)
    assert text.startswith("3 tests, 8 s in all (set-up + call + teardown), 3 CPU-s")
    assert "server          1         4       1           0        5        3" in text
    assert "         7         4        3  tests/a.py" in text   # a line without "cpu" adds none
    assert "per worker" not in text
    workers = summary([{**line, "worker": f"gw{i % 2}"} for i, line in enumerate(lines)])
    assert "\nper worker: gw0 6 s, gw1 2 s\n" in workers


def test_the_cpu_of_a_process_tree_counts_the_children_it_waited_for():
    from tests.testkit.processes import tree_cpu_seconds

    before = tree_cpu_seconds(os.getpid())
    spin = "import time\nend = time.process_time() + 0.3\nwhile time.process_time() < end: pass"
    subprocess.run([sys.executable, "-c", spin], check=True)
    assert tree_cpu_seconds(os.getpid()) - before >= 0.3
