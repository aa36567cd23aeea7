"""glibc's heap thresholds for whole-map scoring: held once, never over the environment's."""

from __future__ import annotations

import os
import platform

import pytest

import costmodel.model.heap as heap


class FakeLibc:
    def __init__(self) -> None:
        self.calls: list[tuple[int, int]] = []

    def mallopt(self, option: int, value: int) -> int:
        self.calls.append((option, value))
        return 1


@pytest.fixture
def libc(monkeypatch):
    fake = FakeLibc()
    monkeypatch.setattr(heap, "_held", None)
    monkeypatch.setattr(heap.ctypes, "CDLL", lambda name: fake)
    monkeypatch.setattr(heap.platform, "libc_ver", lambda: ("glibc", "2.36"))
    for name in heap._ENVIRONMENT:
        monkeypatch.delenv(name, raising=False)
    return fake


def test_both_thresholds_are_held_at_32_mb_once(libc):
    assert heap.hold_tile_buffers() and heap.hold_tile_buffers()
    assert libc.calls == [(-3, 32 << 20), (-1, 32 << 20)]       # M_MMAP_THRESHOLD, M_TRIM_THRESHOLD


@pytest.mark.parametrize("name, value", [("MALLOC_TRIM_THRESHOLD_", "1000000"), ("GLIBC_TUNABLES", "glibc.malloc.trim_threshold=1")])
def test_a_setting_of_the_environment_is_left_alone(libc, monkeypatch, name, value):
    monkeypatch.setenv(name, value)
    assert not heap.hold_tile_buffers()
    assert libc.calls == []


def test_other_c_libraries_are_left_alone(libc, monkeypatch):
    monkeypatch.setattr(heap.platform, "libc_ver", lambda: ("", ""))
    assert not heap.hold_tile_buffers()
    assert libc.calls == []


@pytest.mark.skipif(platform.libc_ver()[0] != "glibc", reason="glibc only")
def test_this_process_holds_them_after_a_cpu_scorer_is_made():
    from costmodel.model.dense import DenseScorer
    from tests.testkit.dense import random_model

    DenseScorer(random_model(["elevation"], 8).network, 8)
    assert heap._held is not any(name in os.environ for name in heap._ENVIRONMENT)
