"""A costmap as JSON, ``.npy``, PNG, or a nav2 ``nav_msgs/OccupancyGrid``.

OccupancyGrid scaling (documented in docs/api.md): a cost ``c`` becomes
``round(100 · (c − free) / (lethal − free))`` clipped to 0…100, with ``free = 1`` (the
lowest cost of easy terrain, thesis Eq. 6-10) and ``lethal = c_max = 10`` (the Eq. 9 bound)
by default; unknown (NaN) cells become −1. Rows run from the bottom row up, x fastest, the
same order as OccupancyGrid's ``data`` from its origin (the lower-left corner).
"""

from __future__ import annotations

import io
import threading

import numpy as np

from costmodel import TerrainMap

FREE_COST = 1.0
LETHAL_COST = 10.0
_RENDER_LOCK = threading.Lock()  # pyplot keeps global state: one figure at a time


def rows_with_nulls(costs: np.ndarray) -> list[list[float | None]]:
    """Nested rows, NaN as None (JSON null)."""
    values = costs.astype(object)
    values[np.isnan(costs)] = None
    return values.tolist()


def npy_bytes(costs: np.ndarray) -> bytes:
    buffer = io.BytesIO()
    np.save(buffer, costs, allow_pickle=False)
    return buffer.getvalue()


def occupancy_values(costs: np.ndarray, free: float = FREE_COST, lethal: float = LETHAL_COST) -> np.ndarray:
    """int8 occupancy 0..100 (−1 unknown) from costs, linear between ``free`` and ``lethal``."""
    scaled = np.clip(np.rint(100.0 * (costs - free) / (lethal - free)), 0, 100)
    return np.where(np.isnan(costs), -1, scaled).astype(np.int8)


def occupancy_grid(costs: np.ndarray, info: dict, free: float = FREE_COST, lethal: float = LETHAL_COST) -> dict:
    """A nav_msgs/OccupancyGrid message as rosbridge JSON."""
    height, width = costs.shape
    return {"header": {"frame_id": info["frame"], "stamp": {"sec": 0, "nanosec": 0}},
            "info": {"resolution": info["resolution"], "width": width, "height": height,
                     "origin": {"position": {"x": info["origin"][0], "y": info["origin"][1], "z": 0.0},
                                "orientation": {"x": 0.0, "y": 0.0, "z": 0.0, "w": 1.0}}},
            "data": occupancy_values(costs, free, lethal).ravel().tolist()}


def png_bytes(costs: np.ndarray, info: dict, title: str) -> bytes:
    """The costmap drawn over the map's area (row 0 at the bottom) with a colour bar."""
    from costmodel import render

    area = TerrainMap({"cost": costs}, info["resolution"], info["origin"][0], info["origin"][1], info["frame"])
    with _RENDER_LOCK:
        fig, (ax,) = render.panels(1)
        render.draw_grid(ax, costs, area, title, cmap="magma", label="cost")
        buffer = io.BytesIO()
        fig.tight_layout()
        fig.savefig(buffer, format="png", dpi=110)
        render.plt.close(fig)
    return buffer.getvalue()
