"""One test terrain of bench/paths.py: its observed map, every planner's paths on its pairs judged
on the truth, and the RMSE parts of the floor figures — in this process or, with
``--workers N``, in a process of a pool (each test terrain is independent of the others; the
models and classifiers travel to the workers pickled)."""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

import planner
from bench.floor import squared_errors
from bench.pairs import bench_pairs, path_stuck
from bench.path_figures import draw_pair
from bench.path_models import Settings
from bench.path_stats import OBJECTIVE, PLANNERS
from bench.stuck_paths import PRICED, ConstrainedRecords, failure_lambda, p_stuck_layer, plan_constrained

POSE_TRUTH_DRAWS = 16


def plan_pair(costs: dict, start, goal) -> dict:
    """Each planner's path (cells) between start and goal; None where it has no costmap."""
    out: dict = {}
    for name, (mean, sigma, risk) in costs.items():
        if mean is None:
            out[name] = None
            continue
        path = planner.plan(mean, start, goal, objective=OBJECTIVE, sigma=sigma, risk=risk)
        out[name] = path.cells if path.found else None
    return out


def mapped(terrain, robot: str, seed: int):
    """The robot's observed map of the whole terrain, sensed from poses 1 m apart."""
    from costmodel.sim.seeds import stream
    from costmodel.sim.sensors import observe_map

    size = terrain.map.size_m[0]
    grid = np.arange(0.5, size, 1.0)
    x, y = np.meshgrid(grid, grid)
    return observe_map(terrain, robot, x.ravel(), y.ravel(), stream(seed, "bench-paths", robot, "map"))


@dataclass
class TerrainRecords:
    """What bench/paths.py keeps of its test terrains: per case and planner the regrets and stuck
    flags, the constrained (``learned_pmax``) and priced (``learned_lambda``) plans' records,
    the floor figures' squared errors, whether the model gave σ, and the figures drawn."""

    constrained: ConstrainedRecords
    priced: ConstrainedRecords
    records: dict = field(default_factory=dict)
    rmse_parts: dict = field(default_factory=dict)
    sigma_available: dict = field(default_factory=dict)
    drawn: list = field(default_factory=list)

    @classmethod
    def empty(cls, settings: Settings, p_max: dict, factors: dict) -> TerrainRecords:
        """No terrain yet, with each robot's p_max and λ factor."""
        return cls(ConstrainedRecords(setting=p_max), ConstrainedRecords(setting=factors, name=PRICED,
                                                                         option="failure_factor"),
                   {case: {name: {"regret": [], "stuck": []} for name in PLANNERS + ("oracle",)}
                    for case in settings.cases},
                   {case: {} for case in settings.cases}, {case: False for case in settings.cases})

    def extend(self, other: TerrainRecords) -> None:
        """Append ``other``'s terrains (of the same settings) to these."""
        self.constrained.extend(other.constrained)
        self.priced.extend(other.priced)
        for case, per_planner in other.records.items():
            for name, values in per_planner.items():
                for key, items in values.items():
                    self.records[case][name][key] += items
        for case, parts in other.rmse_parts.items():
            for key, errors in parts.items():
                self.rmse_parts[case].setdefault(key, []).extend(errors)
        for case, available in other.sigma_available.items():
            self.sigma_available[case] |= available
        self.drawn += other.drawn


def terrain_records(seed: int, settings: Settings, models: dict, classifiers: dict, p_max: dict, factors: dict,
                    figures: Path | None, log=lambda text: None) -> TerrainRecords:
    """The records of the test terrain of ``seed`` for every case of ``settings``: ``models``
    ``{case: (model, constant, seconds)}``, ``classifiers`` ``{robot: (classifier, seconds)}``,
    ``p_max`` and ``factors`` (λ's) per robot; the first pair of the first test terrain drawn
    into ``figures`` (None: none)."""
    from costmodel.model.costmaps import planning_costmap
    from costmodel.model.geometric import GeometricModel
    from costmodel.sim import generate_terrain, simulate_run, stuck_mask, truth_fields
    from costmodel.sim.truth import pose_truth

    out = TerrainRecords.empty(settings, p_max, factors)
    terrain = generate_terrain(seed, size_m=settings.size_m)
    for robot in sorted({robot for robot, _ in settings.cases}):
        cases = [case for case in settings.cases if case[0] == robot]
        truths = truth_fields(terrain, robot, methods=[cost for _, cost in cases],
                              headings=settings.truth_headings, draws=settings.truth_draws)
        stuck = stuck_mask(terrain, robot, settings.truth_headings)
        observed = mapped(terrain, robot, seed)
        run = simulate_run(terrain, robot, seed)
        pose_truths = pose_truth(terrain, run, methods=[cost for _, cost in cases], draws=POSE_TRUTH_DRAWS)
        geometric = planning_costmap(GeometricModel(robot), observed).mean
        learned = {case: planning_costmap(models[case][0], observed) for case in cases}
        p_stuck = p_stuck_layer(classifiers[robot][0], observed)
        eligible = np.isfinite(geometric if geometric.ndim == 2 else geometric.min(axis=0))
        eligible &= ~stuck.any(axis=0)
        for scored in learned.values():
            eligible &= np.isfinite(scored.mean if scored.mean.ndim == 2 else scored.mean.min(axis=0))
        pairs = bench_pairs(eligible, terrain.map.resolution, settings, seed, robot)
        shortest = np.ones(terrain.map.shape)
        for case in cases:
            truth = truths[case[1]].mean
            model_costs = learned[case]
            out.sigma_available[case] |= model_costs.sigma is not None
            costs = {"oracle": (truth, None, 0.0), "learned": (model_costs.mean, None, 0.0),
                     "learned_k1": (model_costs.mean if model_costs.sigma is not None else None,
                                    model_costs.sigma, 1.0),
                     "geometric": (geometric, None, 0.0), "shortest": (shortest, None, 0.0)}
            for start, goal in pairs:
                paths = plan_pair(costs, start, goal)
                best = planner.path_cost(truth, paths["oracle"], OBJECTIVE)
                for name, cells in paths.items():
                    if cells is None:
                        continue
                    value = planner.path_cost(truth, cells, OBJECTIVE)
                    out.records[case][name]["regret"].append(value / best - 1.0)
                    out.records[case][name]["stuck"].append(path_stuck(stuck, cells))
                out.constrained.add(case, plan_constrained(model_costs.mean, p_stuck, start, goal, OBJECTIVE,
                                                           p_max[robot]),
                                    truth, stuck, paths["oracle"], paths["learned"], OBJECTIVE)
                lam = failure_lambda(model_costs.mean, factors[robot])
                out.priced.add(case, plan_constrained(model_costs.mean, p_stuck, start, goal, OBJECTIVE, None, lam),
                               truth, stuck, paths["oracle"], paths["learned"], OBJECTIVE)
                if figures is not None and seed == settings.seeds[0] and (start, goal) == pairs[0]:
                    out.drawn.append(draw_pair(figures, case, seed, terrain, truth, paths, start, goal, OBJECTIVE))
            model, constant, _ = models[case]
            for key, errors in squared_errors(model, constant, observed, run, truth, pose_truths).items():
                out.rmse_parts[case].setdefault(key, []).append(errors)
        log(f"terrain {seed} {robot}: {len(pairs)} pairs")
    return out


def log_to_stderr(text: str) -> None:
    """A worker's log line (a module function: a pool pickles it by name)."""
    import sys

    print(text, file=sys.stderr, flush=True)

