"""The warm-up's state for readiness (app/service/warming.py), on a hand-moved clock: pending
steps with their seconds, a failed step named, ``warm`` at the end or past the deadline
(``late``) however long a step blocks."""

from __future__ import annotations

import pytest

from app.service.warming import Warming


class Clock:
    def __init__(self) -> None:
        self.now = 1000.0

    def __call__(self) -> float:
        return self.now


def test_pending_steps_then_warm():
    clock = Clock()
    warming = Warming(deadline_s=300.0, clock=clock)
    with warming.step("planner"):
        clock.now += 2.5
        assert warming.state() == {"seconds": 2.5, "pending": {"planner": 2.5}, "failed": [], "late": False}
        clock.now += 1.0
        assert warming.state()["pending"] == {"planner": 3.5} and not warming.warm
    warming.done.set()
    assert warming.warm and warming.state() is None


def test_a_failed_step_is_named_and_the_warm_up_goes_on():
    warming = Warming(clock=Clock())
    with pytest.raises(RuntimeError):
        with warming.step("compute workers"):
            raise RuntimeError("no worker")
    warming.done.set()
    assert warming.warm and warming.state()["failed"] == ["compute workers"] and warming.state()["pending"] == {}


def test_a_step_that_never_ends_is_late_and_warm_turns_true_at_the_deadline():
    clock = Clock()
    warming = Warming(deadline_s=300.0, clock=clock)
    with warming.step("compute workers"):  # (a starved forkserver: the step's wait has not returned)
        clock.now += 299.0
        assert not warming.warm and not warming.state()["late"]
        clock.now += 2.0
        assert warming.warm and warming.state() == {"seconds": 301.0, "pending": {"compute workers": 301.0},
                                                    "failed": [], "late": True}


class StepsSeen(Warming):
    """A warming that lists the steps entered, in order."""

    def __init__(self) -> None:
        super().__init__()
        self.seen: list[str] = []

    def step(self, name: str):
        self.seen.append(name)
        return super().step(name)


@pytest.mark.slow  # imports the service's app and builds its routes' validators: ~1.5 CPU-s
@pytest.mark.parametrize("warm_up, loads", [(True, ["planner", "default models"]), (False, [])])
def test_the_warm_up_setting_leaves_the_loads_to_first_use_and_starts_the_pools(monkeypatch, warm_up, loads):
    import threading
    from types import SimpleNamespace

    import planner
    from fastapi import FastAPI

    from app.service.app import warm_up as run_warm_up

    done = []
    monkeypatch.setattr(planner, "warm_up", lambda: done.append("planner"))
    monkeypatch.setattr("gc.freeze", lambda: done.append("freeze"))
    robots = SimpleNamespace(list_robots=lambda: done.append("default models") or [])
    context = SimpleNamespace(settings=SimpleNamespace(warm_up=warm_up), warming=StepsSeen(), store=robots,
                              compute=SimpleNamespace(start=lambda: done.append("compute workers")))
    parse_up = threading.Event()
    parse_up.set()
    # in a thread of its own, as the service runs it (the warm-up lowers its thread's priority)
    thread = threading.Thread(target=run_warm_up, args=(context, FastAPI(), parse_up))
    thread.start()
    thread.join(60)
    assert context.warming.seen == ["routes", *loads, "compute workers", "garbage collector freeze", "parse workers"]
    assert done == [*loads, "compute workers", "freeze"]
    assert context.warming.done.is_set() and context.warming.state() is None
