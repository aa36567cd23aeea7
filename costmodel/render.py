"""PNG figures of maps, costmaps and paths (matplotlib, headless).

Every panel is drawn in world coordinates with the map's lower-left origin (SPEC §3), so
height maps, costmaps and driven or planned paths line up across figures.
"""

from __future__ import annotations

import os
from collections.abc import Sequence
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
from matplotlib.axes import Axes  # noqa: E402
from matplotlib.figure import Figure  # noqa: E402

from costmodel.terrain_map import TerrainMap  # noqa: E402


def map_extent(terrain: TerrainMap) -> tuple[float, float, float, float]:
    """``(left, right, bottom, top)`` of the map in metres, for ``imshow(extent=...)``."""
    width, height = terrain.size_m
    return terrain.origin_x, terrain.origin_x + width, terrain.origin_y, terrain.origin_y + height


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
