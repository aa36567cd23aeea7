"""tests/testkit/idle_cores.py: the workers of ``make check`` follow the cores' idle share now."""

from __future__ import annotations

from tests.testkit import idle_cores


def sampled(monkeypatch, idle_jiffies: int, total_jiffies: int, cores: int = 2) -> None:
    readings = iter([(1000, 5000), (1000 + idle_jiffies, 5000 + total_jiffies)])
    monkeypatch.setattr(idle_cores, "cpu_times", lambda: next(readings))
    monkeypatch.setattr(idle_cores.time, "sleep", lambda seconds: None)
    monkeypatch.setattr(idle_cores.os, "cpu_count", lambda: cores)


def test_two_idle_cores_get_two_workers(monkeypatch):
    sampled(monkeypatch, idle_jiffies=58, total_jiffies=60)
    assert idle_cores.check_workers() == 2


def test_busy_cores_get_one_process(monkeypatch):
    sampled(monkeypatch, idle_jiffies=20, total_jiffies=60)  # two thirds of a core idle
    assert idle_cores.check_workers() == 0


def test_the_machine_is_read_from_proc_stat():
    idle, total = idle_cores.cpu_times()
    assert 0 <= idle <= total
    assert 0.0 <= idle_cores.idle_cores(0.05) <= (idle_cores.os.cpu_count() or 1) + 1e-9
