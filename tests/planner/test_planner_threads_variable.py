"""TERREX_PLAN_THREADS=1 keeps every search on one thread (planner.two_threads.wanted)."""

from planner import two_threads


def test_the_variable_keeps_a_plan_the_gate_would_split_on_one_thread(monkeypatch):
    monkeypatch.setattr(two_threads, "cores", lambda: 2)
    monkeypatch.setattr(two_threads, "load", lambda: 1.2)  # a core idle: the gate splits a long plan
    monkeypatch.delenv(two_threads.THREADS_VARIABLE, raising=False)
    assert two_threads.wanted(two_threads.MIN_REACH, 1)
    monkeypatch.setenv(two_threads.THREADS_VARIABLE, "1")
    assert not two_threads.wanted(two_threads.MIN_REACH, 1)
    monkeypatch.setenv(two_threads.THREADS_VARIABLE, "2")  # any other value: the gate decides
    assert two_threads.wanted(two_threads.MIN_REACH, 1)
