"""PNG figures of maps, costmaps, paths and trainings (matplotlib, headless): the drawing
primitives and the figures the CLI and the benchmarks write (a costmap beside its height map,
one panel per heading bin, planned paths over a costmap, a model card's learning curve).

Every panel is drawn in world coordinates with the map's lower-left origin (SPEC §3), so
height maps, costmaps and driven or planned paths line up across figures.
"""

from __future__ import annotations

import os
from collections.abc import Sequence
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt
import numpy as np
from matplotlib.axes import Axes
from matplotlib.figure import Figure

from costmodel.core.terrain_map import TerrainMap


def map_extent(terrain: TerrainMap) -> tuple[float, float, float, float]:
    """``(left, right, bottom, top)`` of the map in metres, for ``imshow(extent=...)``."""
    return terrain.geometry.extent(terrain.shape)


def draw_grid(ax: Axes, values: np.ndarray, terrain: TerrainMap, title: str, cmap: str = "viridis",
              label: str = "", vmin: float | None = None, vmax: float | None = None) -> None:
    """One ``[H, W]`` array over the map's area (row 0 at the bottom); NaN cells stay blank."""
    image = ax.imshow(np.ma.masked_invalid(values), origin="lower", extent=map_extent(terrain),
                      cmap=cmap, vmin=vmin, vmax=vmax, interpolation="nearest")
    ax.figure.colorbar(image, ax=ax, shrink=0.8, label=label)
    ax.set_title(title)
    ax.set_xlabel("x [m]")
    ax.set_ylabel("y [m]")
    ax.set_aspect("equal")


def draw_path(ax: Axes, x: np.ndarray, y: np.ndarray, values: np.ndarray | None = None,
              color: str = "red", label: str | None = None, cmap: str = "inferno",
              vmin: float | None = None, vmax: float | None = None) -> None:
    """A path in world metres: a line, or dots coloured by ``values`` (e.g. per-pose cost)."""
    if values is None:
        ax.plot(x, y, color=color, linewidth=1.5, label=label)
        return
    points = ax.scatter(x, y, c=values, s=4, cmap=cmap, vmin=vmin, vmax=vmax, label=label)
    ax.figure.colorbar(points, ax=ax, shrink=0.8, label="cost")


def panels(count: int, size: float = 5.0) -> tuple[Figure, Sequence[Axes]]:
    """A figure with ``count`` side-by-side panels."""
    fig, axes = plt.subplots(1, count, figsize=(size * count, size), squeeze=False)
    return fig, list(axes[0])


def save(fig: Figure, path: str | os.PathLike) -> Path:
    """Write ``fig`` as PNG (creating folders) and release it."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


def cheapest_heading(costmap: np.ndarray) -> np.ndarray:
    """``[H, W]``: an oriented costmap ``[K, H, W]`` as its cheapest heading per cell (NaN
    where every heading is unknown); a 2-D costmap as it is."""
    values = np.asarray(costmap, dtype=np.float32)
    if values.ndim == 3:
        with np.errstate(invalid="ignore"):
            values = np.fmin.reduce(values, axis=0)
    return values


def paths_figure(costmap: np.ndarray, paths: Sequence, path: str | os.PathLike, title: str | None = None) -> Path:
    """The costmap in cell units (row 0 at the bottom, unknown cells blank; an oriented one as its
    cheapest heading) with each found path of ``paths`` (``planner.PlannedPath``) and the start
    and goal of the first."""
    values = cheapest_heading(costmap)
    # the map only gives the drawing its extent; blocked (infinite) cells are drawn blank anyway
    grid = TerrainMap(layers={"cost": np.where(np.isinf(values), np.nan, values)}, resolution=1.0)
    fig, (ax,) = panels(1, size=7.0)
    finite = values[np.isfinite(values)]
    title = title or ", ".join(f"{planned.method} path, {planned.objective}" for planned in paths[:1])
    draw_grid(ax, values, grid, title, cmap="viridis", label="cost",
              vmin=float(finite.min()) if finite.size else None,
              vmax=float(np.percentile(finite, 99)) if finite.size else None)
    ax.set_xlabel("col")
    ax.set_ylabel("row")
    found = [planned for planned in paths if planned.found]
    for planned, color in zip(found, ("red", "white", "orange", "cyan")):
        points = planned.points + 0.5  # cell (r, c) spans [r, r+1] x [c, c+1] in these axes
        draw_path(ax, points[:, 1], points[:, 0], color=color, label=f"{planned.method}: cost {planned.cost:.4g}")
    if found:
        ends = found[0].points + 0.5
        ax.plot(ends[0, 1], ends[0, 0], "o", color="white", markeredgecolor="black", label="start")
        ax.plot(ends[-1, 1], ends[-1, 0], "*", color="white", markeredgecolor="black",
                markersize=12, label="goal")
        ax.legend(loc="upper left", fontsize=8)
    return save(fig, path)


def _costmap_title(model, heading) -> str:
    """What a costmap panel shows: the model, and the heading selection of a robot-frame model."""
    title = f"costmap: {model.name} ({model.cost_method})"
    if model.headings == 1:
        return title
    if heading == "min":
        return f"{title}\nleast over K = {model.headings} headings"
    return f"{title}\nheading bin {heading} of {model.headings} ({360 * heading / model.headings:g}°)"


def costmap_figure(terrain: TerrainMap, costs: np.ndarray, model, path: str | os.PathLike, run=None,
                   heading: str | int = "min") -> Path:
    """Height map and costmap ``[H, W]`` of ``model`` (a CostModel) side by side; the run's
    driven path on both when given."""
    fig, (height_ax, cost_ax) = panels(2)
    draw_grid(height_ax, terrain.layer("elevation"), terrain, "height map", "terrain", "elevation [m]")
    draw_grid(cost_ax, costs, terrain, _costmap_title(model, heading), "magma", "cost")
    if run is not None:
        for ax in (height_ax, cost_ax):
            draw_path(ax, run.trajectory.x, run.trajectory.y, label="driven path")
            ax.legend(loc="upper right")
    return save(fig, path)


def heading_costmaps_figure(terrain: TerrainMap, costs: np.ndarray, model, path: str | os.PathLike, run=None,
                            bins: list[int] | None = None) -> Path:
    """A grid of small panels, one per heading bin of ``costs`` ``[K, H, W]`` (or the listed
    ``bins``), on one colour scale, each with an arrow along its heading."""
    import math

    from costmodel.model.oriented import bin_heading

    count = costs.shape[0]
    bins = list(range(count)) if bins is None else bins
    columns = min(len(bins), 4)
    rows = math.ceil(len(bins) / columns)
    fig, axes = plt.subplots(rows, columns, figsize=(3.2 * columns + 1.0, 3.4 * rows), squeeze=False,
                             layout="constrained")
    scored = costs[np.isfinite(costs)]
    vmin, vmax = (float(scored.min()), float(scored.max())) if scored.size else (None, None)
    left, right, bottom, top = map_extent(terrain)
    for ax, k in zip(axes.ravel(), bins):
        image = ax.imshow(np.ma.masked_invalid(costs[k]), origin="lower", extent=(left, right, bottom, top),
                          cmap="magma", vmin=vmin, vmax=vmax, interpolation="nearest")
        theta, half = bin_heading(k, count), 0.1 * min(right - left, top - bottom)
        x, y = left + 0.15 * (right - left), bottom + 0.15 * (top - bottom)
        ax.annotate("", xy=(x + half * math.cos(theta), y + half * math.sin(theta)),
                    xytext=(x - half * math.cos(theta), y - half * math.sin(theta)),
                    arrowprops={"arrowstyle": "->", "color": "cyan", "lw": 2})
        if run is not None:
            ax.plot(run.trajectory.x, run.trajectory.y, color="red", linewidth=0.8)
        ax.set_title(f"bin {k}: {360 * k / count:g}°", fontsize=9)
        ax.set_xticks([])
        ax.set_yticks([])
        ax.set_aspect("equal")
    for ax in axes.ravel()[len(bins):]:
        ax.axis("off")
    fig.suptitle(f"{model.name} ({model.cost_method}): K = {count} headings", fontsize=11)
    fig.colorbar(image, ax=axes.ravel().tolist(), shrink=0.8, label="cost")
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=110)  # not save(): constrained layout, no tight_layout
    plt.close(fig)
    return path


def plot_learning_curve(curve: dict, path: str | os.PathLike, title: str = "learning curve") -> Path:
    """A model card's ``learning_curve``: training and validation MAPE per epoch (left) and
    validation RMSE (right), as PNG."""
    fig, (loss_ax, rmse_ax) = panels(2)
    epochs = curve["epoch"]
    loss_ax.plot(epochs, curve["loss"], label="training MAPE")
    if any(value is not None for value in curve["val_loss"]):
        loss_ax.plot(epochs, curve["val_loss"], label="validation MAPE")
        rmse_ax.plot(epochs, curve["val_rmse"], color="tab:green")
    loss_ax.set(title=title, xlabel="epoch", ylabel="MAPE [%]")
    loss_ax.legend()
    rmse_ax.set(title="validation RMSE", xlabel="epoch", ylabel="RMSE [cost]")
    return save(fig, path)
