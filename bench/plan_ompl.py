"""OMPL cases of bench/plan.py (its docstring describes them): plans on a 512² smooth costmap,
now and as before, and on an oriented ``[16, 512, 512]`` one beside the unoriented map."""

from __future__ import annotations

import math
import statistics

import numpy as np

import planner
from planner.synthetic import smooth_costmap


def ompl_case(repeat: int) -> dict:
    """OMPL per plan, now and as before (see the module docstring), interleaved."""
    import planner.methods.ompl as ompl

    costmap = smooth_costmap(512)
    start, goal = (10, 10), (500, 500)
    grid = planner.plan(costmap, start, goal, objective="cost_distance", corner_cutting=False)
    now_rules = (ompl.STOP_AT, ompl.LENGTH_UNITS)
    before_rules: tuple[float, frozenset[str]] = (0.0, frozenset())  # threshold 0 is never met: the whole time limit, as before

    def run(method: str, rules: tuple, time_limit: float):
        def call():
            ompl.STOP_AT, ompl.LENGTH_UNITS = rules
            try:
                return planner.plan(costmap, start, goal, method=method, time_limit=time_limit)
            finally:
                ompl.STOP_AT, ompl.LENGTH_UNITS = now_rules
        return call

    planner.plan(costmap, start, goal, method="ompl:rrtstar", time_limit=0.2)  # load OMPL
    fns = {f"{name}_{when}": run(f"ompl:{name}", rules, limit)
           for name in ("rrtstar", "bitstar")
           for when, rules, limit in (("now", now_rules, 10.0), ("before", before_rules, ompl.DEFAULT_TIME_LIMIT))}
    return {"grid_optimum": grid.cost, **continuous_plans(fns, {name: grid.cost for name in fns}, repeat)}


def continuous_plans(fns: dict, optimum: dict, repeat: int) -> dict:
    """OMPL plans ``fns`` interleaved round by round: median seconds (the plans' own), gap to
    each one's grid ``optimum`` and motions measured per second."""
    times: dict = {name: [] for name in fns}
    gaps: dict = {name: [] for name in fns}
    rates: dict = {name: [] for name in fns}
    for _ in range(repeat):
        for name, fn in fns.items():
            path = fn()
            times[name].append(path.seconds)
            gaps[name].append(path.cost / optimum[name] - 1.0 if path.found else float("inf"))
            rates[name].append(path.expanded / path.seconds)
    return {"seconds": {k: statistics.median(v) for k, v in times.items()},
            "gap_to_grid_optimum": {k: statistics.median(v) for k, v in gaps.items()},
            "motions_per_s": {k: statistics.median(v) for k, v in rates.items()}}


def heading_costmap(costmap: np.ndarray, headings: int = 16, amplitude: float = 0.5,
                    uphill: float = math.pi / 4) -> np.ndarray:
    """``[headings, H, W]``: ``costmap`` × (1 + amplitude·cos(θ_k − uphill)) — dearer heading
    towards ``uphill`` (rad, from +col towards +row), cheaper away from it: a costmap whose
    opposite headings differ, as a slope's do (NaN stays NaN)."""
    angles = 2.0 * math.pi * np.arange(headings) / headings
    return costmap[None] * (1.0 + amplitude * np.cos(angles - uphill))[:, None, None]


def ompl_oriented_case(repeat: int) -> dict:
    """OMPL on an oriented [16, 512, 512] costmap (:func:`heading_costmap` of the smooth map),
    beside the same plans on the unoriented smooth map, interleaved: per-plan seconds, gap to
    each one's own grid optimum (oriented: 8-connected, the moves' bins) and motions per second.
    From the far corner towards the start the oriented map is uphill (dearer)."""
    flat = smooth_costmap(512)
    maps = {"unoriented": flat, "oriented": heading_costmap(flat)}
    start, goal = (10, 10), (500, 500)
    optimum = {kind: planner.plan(c, start, goal, objective="cost_distance", corner_cutting=False).cost
               for kind, c in maps.items()}
    planner.plan(flat, start, goal, method="ompl:rrtstar", time_limit=0.2)  # load OMPL
    fns = {f"{name}_{kind}": (lambda c=c, name=name: planner.plan(c, start, goal, method=f"ompl:{name}",
                                                                   time_limit=10.0))
           for name in ("rrtstar", "sorrtstar") for kind, c in maps.items()}  # (BIT*: not on oriented maps)
    timed = continuous_plans(fns, {name: optimum[name.split("_")[1]] for name in fns}, repeat)
    seconds = timed["seconds"]
    return {"grid_optimum": optimum, **timed,
            "oriented_over_unoriented": {name: seconds[f"{name}_oriented"] / seconds[f"{name}_unoriented"]
                                         for name in ("rrtstar", "sorrtstar")}}
