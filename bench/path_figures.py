"""The figure of bench/paths.py: one pair's paths over the truth (cheapest heading)."""

from __future__ import annotations

from pathlib import Path

import numpy as np

import planner


def draw_pair(folder: Path, case: tuple[str, str], seed: int, terrain, truth: np.ndarray, paths: dict,
              start, goal, objective: str) -> Path:
    """The truth (cheapest heading) with the five paths of one pair, each with its cost on the
    truth under ``objective``."""
    from costmodel import render

    fig, (ax,) = render.panels(1, size=7.0)
    values = np.fmin.reduce(truth, axis=0) if truth.ndim == 3 else truth
    render.draw_grid(ax, values, terrain.map, f"{case[0]} {case[1]}: truth (cheapest heading), terrain {seed}",
                     cmap="magma", label="expected cost")
    colours = {"oracle": "white", "learned": "deepskyblue", "learned_k1": "lime", "geometric": "orange",
               "shortest": "red"}
    res = terrain.map.resolution
    for name, cells in paths.items():
        if cells is None:
            continue
        cost = planner.path_cost(truth, cells, objective)
        ax.plot((cells[:, 1] + 0.5) * res, (cells[:, 0] + 0.5) * res, color=colours[name], linewidth=1.6,
                label=f"{name}: {cost * res:.1f}")
    ax.plot((start[1] + 0.5) * res, (start[0] + 0.5) * res, "o", color="white", markeredgecolor="black")
    ax.plot((goal[1] + 0.5) * res, (goal[0] + 0.5) * res, "*", color="white", markeredgecolor="black",
            markersize=12)
    ax.legend(loc="upper left", fontsize=8, title="truth cost x m")
    return render.save(fig, folder / f"paths_{case[0]}_{case[1]}.png")
