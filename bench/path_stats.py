"""The figures of bench/paths.py from its records: per case and pooled, the regret's median
and 90th percentile and the stuck fraction of each planner."""

from __future__ import annotations

from typing import Any

import numpy as np

from bench.path_models import Settings

PLANNERS = ("learned", "learned_k1", "geometric", "shortest")
OBJECTIVE = "cost_distance"


def aggregate(records: dict, settings: Settings, sigma_available: dict) -> dict:
    """The JSON figures from the per-case regret and stuck records."""
    def stats(values: list) -> tuple:
        if not values:
            return None, None
        return float(np.median(values)), float(np.percentile(values, 90))

    pooled: dict[str, dict[str, list]] = {name: {"regret": [], "stuck": []} for name in PLANNERS + ("oracle",)}
    cases = []
    for (robot, cost), per_planner in records.items():
        entry = {"robot": robot, "cost": cost, "paths": len(per_planner["oracle"]["regret"]),
                 "regret_median": {}, "regret_p90": {}, "stuck_fraction": {}}
        for name, values in per_planner.items():
            pooled[name]["regret"] += values["regret"]
            pooled[name]["stuck"] += values["stuck"]
            if name == "oracle":
                entry["oracle_stuck_fraction"] = float(np.mean(values["stuck"])) if values["stuck"] else None
                continue
            entry["regret_median"][name], entry["regret_p90"][name] = stats(values["regret"])
            entry["stuck_fraction"][name] = float(np.mean(values["stuck"])) if values["stuck"] else None
        cases.append(entry)
    result: dict[str, Any] = {"regret_median": {}, "regret_p90": {}, "stuck_fraction": {}}
    for name in PLANNERS:
        result["regret_median"][name], result["regret_p90"][name] = stats(pooled[name]["regret"])
        result["stuck_fraction"][name] = float(np.mean(pooled[name]["stuck"])) if pooled[name]["stuck"] else None
    oracle = pooled["oracle"]
    result["oracle_stuck_fraction"] = float(np.mean(oracle["stuck"])) if oracle["stuck"] else None
    result["oracle_regret_max"] = float(np.max(oracle["regret"])) if oracle["regret"] else None
    result["pairs"] = settings.pairs
    result["terrains"] = list(settings.seeds)
    result["paths"] = {name: len(pooled[name]["regret"]) for name in PLANNERS}
    result["objective"] = OBJECTIVE
    result["truth"] = {"headings": settings.truth_headings, "draws": settings.truth_draws,
                       "size_m": settings.size_m}
    result["sigma"] = ("available" if all(sigma_available.values()) else
                       "unavailable: the learned models give no σ (--members 1), so learned_k1 is null")
    result["cases"] = cases
    return result
