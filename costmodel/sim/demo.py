"""The simulator demo: both robots on one terrain, and what each area costs each robot.

Writes PNG figures (via ``costmodel.render``) and the two run files; the figures in
docs/figures/sim_*.png are this demo's output for seed 0.
"""

from __future__ import annotations

import json
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from skimage.color import lab2rgb

from costmodel import render
from costmodel.core.costs import compute_costs
from costmodel.io.h5files import write_run
from costmodel.core.run import Run
from costmodel.sim.areas import AREA_NAMES
from costmodel.sim.bodies import SIMULATED_ROBOTS
from costmodel.sim.seeds import derived_seed
from costmodel.sim.simulate import iter_runs, simulate_run
from costmodel.sim.terrain import SimTerrain, generate_terrain

# Compared for both robots: velocity is computed for spot too (from its simulated
# trajectory, with the same compute_costs), although its run files carry only "angle".
COMPARED_METHODS = ("velocity", "slope")
AREA_TERRAIN_M = 12.0      # side of the single-area terrains of the per-area comparison
PATH_COST_MAX = 6.0        # top of the path colour scale (costs above it show as the top colour)
DISPLAY_LIGHTNESS = 65.0   # Lab L used to show the a, b layers (the map has no L)


@dataclass(frozen=True)
class AreaCosts:
    """Per-area mean cost of each robot and method over several terrains.

    ``mean[robot][method]`` and ``sem[robot][method]`` are arrays over ``areas``: the mean over
    runs of each run's mean cost, and its standard error.
    """

    areas: tuple[str, ...]
    mean: dict[str, dict[str, np.ndarray]]
    sem: dict[str, dict[str, np.ndarray]]
    runs: int

    def to_dict(self) -> dict:
        """JSON-friendly form (NaN becomes None)."""
        def listed(values: np.ndarray) -> list:
            return [None if not np.isfinite(v) else round(float(v), 4) for v in values]
        return {"areas": list(self.areas), "terrains_per_area": self.runs,
                "mean": {r: {m: listed(v) for m, v in by.items()} for r, by in self.mean.items()},
                "sem": {r: {m: listed(v) for m, v in by.items()} for r, by in self.sem.items()}}


def colour_image(terrain: SimTerrain) -> np.ndarray:
    """RGB ``[H, W, 3]`` of the map's Lab ``a, b`` at a fixed lightness."""
    lab = np.stack([np.full(terrain.map.shape, DISPLAY_LIGHTNESS), terrain.map.layer("a"),
                    terrain.map.layer("b")], axis=-1)
    return lab2rgb(lab)


def area_costs(seed: int, terrains: int, methods: tuple[str, ...] = COMPARED_METHODS,
               size_m: float = AREA_TERRAIN_M) -> AreaCosts:
    """Mean cost of each area for each robot: ``terrains`` terrains holding only that area.

    Single-area terrains measure the area itself; on mixed terrains the operator backs out of
    what stops the robot, so the poses counted in a hard area would under-sample it. Both
    robots drive the same terrains (same seeds).
    """
    mean: dict[str, dict[str, np.ndarray]] = {r: {m: np.zeros(len(AREA_NAMES)) for m in methods}
                                              for r in SIMULATED_ROBOTS}
    sem: dict[str, dict[str, np.ndarray]] = {r: {m: np.zeros(len(AREA_NAMES)) for m in methods}
                                             for r in SIMULATED_ROBOTS}
    for k, area in enumerate(AREA_NAMES):
        for robot in SIMULATED_ROBOTS:
            per_run = np.array([[compute_costs(run.trajectory, [m], run.c_max)[m].mean() for m in methods]
                                for run in iter_runs(robot, terrains, derived_seed(seed, "demo", area),
                                                     areas=[area], size_m=size_m)])
            for j, method in enumerate(methods):
                mean[robot][method][k] = per_run[:, j].mean()
                sem[robot][method][k] = per_run[:, j].std(ddof=1) / np.sqrt(terrains) if terrains > 1 else np.nan
    return AreaCosts(areas=AREA_NAMES, mean=mean, sem=sem, runs=terrains)


def draw_map_figure(terrain: SimTerrain, runs: dict[str, Run], path: Path) -> Path:
    """Ground height, colour, and each robot's path over its observed map, coloured by its
    velocity cost on one scale (computed alike for both robots)."""
    fig, axes = render.panels(2 + len(runs))
    render.draw_grid(axes[0], terrain.ground, terrain.map, "true ground elevation", "terrain", "m")
    axes[1].imshow(colour_image(terrain), origin="lower", extent=render.map_extent(terrain.map))
    axes[1].set_title(f"colour (Lab a, b at L={DISPLAY_LIGHTNESS:g}) and areas")
    axes[1].set_xlabel("x [m]")
    axes[1].set_ylabel("y [m]")
    rows, cols = np.indices(terrain.map.shape)
    for k, area in enumerate(terrain.patch_areas):
        inside = terrain.patch == k
        if inside.any():
            x, y = terrain.map.cell_centers(rows[inside].mean(), cols[inside].mean())
            axes[1].text(x, y, area, ha="center", va="center", fontsize=9)
    centres_x, centres_y = terrain.map.cell_centers(rows[:, 0], cols[0])
    for ax in axes[1:]:
        ax.contour(centres_x, centres_y, terrain.patch, levels=np.arange(len(terrain.patch_areas)) + 0.5,
                   colors="tab:cyan", linewidths=0.6)
    for ax, (robot, run) in zip(axes[2:], runs.items()):
        values = compute_costs(run.trajectory, ["velocity"], run.c_max)["velocity"]
        render.draw_grid(ax, run.map.layer("elevation"), run.map,
                         f"{robot}: velocity cost (mean {np.nanmean(values):.2f})", "gray",
                         "observed elevation [m]")
        render.draw_path(ax, run.trajectory.x, run.trajectory.y, values, cmap="autumn_r",
                         vmin=1.0, vmax=PATH_COST_MAX)
    return render.save(fig, path)


def draw_area_figure(stats: AreaCosts, path: Path) -> Path:
    """Grouped bars: per-area mean cost of each robot, one panel per method."""
    methods = list(next(iter(stats.mean.values())))
    fig, axes = render.panels(len(methods), size=6.0)
    x = np.arange(len(stats.areas))
    width = 0.8 / len(stats.mean)
    for ax, method in zip(axes, methods):
        for k, robot in enumerate(stats.mean):
            ax.bar(x + (k - (len(stats.mean) - 1) / 2) * width, stats.mean[robot][method], width,
                   yerr=stats.sem[robot][method], capsize=3, label=robot)
        ax.set_xticks(x, stats.areas, rotation=30)
        ax.axhline(1.0, color="black", linewidth=0.8)
        ax.set_ylabel(f"mean {method} cost (Eq. 9)")
        ax.set_title(f"{method} cost per area ({stats.runs} single-area terrains each)")
        ax.legend()
    return render.save(fig, path)


def write_demo(out_dir: str | Path, *, seed: int = 0, terrains: int = 6) -> list[Path]:
    """Simulate both robots on one terrain; write their run files, the map figure, and the
    per-area costs (figure and JSON table) into ``out_dir``. Returns the paths written."""
    out = Path(out_dir)
    terrain = generate_terrain(seed)
    runs = {robot: simulate_run(terrain, robot, seed) for robot in SIMULATED_ROBOTS}
    written = [write_run(out / f"sim_{robot}.h5", run) for robot, run in runs.items()]
    written.append(draw_map_figure(terrain, runs, out / "sim_map.png"))
    stats = area_costs(seed, terrains)
    written.append(draw_area_figure(stats, out / "sim_area_costs.png"))
    table = out / "sim_area_costs.json"
    table.write_text(json.dumps(stats.to_dict(), indent=1) + "\n")
    written.append(table)
    return written
