"""Random mixed plans back to back in one process and from several threads at once
(bench/kernel_fuzz.py): every planner mode, queue and entry point, pooled search states reused
across map sizes, searches stopped midway by a time limit, each answer against an independent
explicit-graph Dijkstra (``bench/kernel_fuzz.py`` runs longer streams, with bounds checks)."""

from __future__ import annotations

from bench.kernel_fuzz import fuzz


def test_random_mixed_plans_back_to_back_are_exact():
    result = fuzz(cases=70, seed=2026, max_side=40)
    assert result["failures"] == []
    kinds = {label.split(":")[0] for label in result["counts"]}
    assert kinds == {"grid_search", "plan", "plan_to_goal"}


def test_random_plans_from_four_threads_at_once_are_exact():
    result = fuzz(cases=48, seed=2027, threads=4, max_side=40)
    assert result["failures"] == [] and sum(result["counts"].values()) == 48
