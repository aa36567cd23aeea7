"""A costmap as JSON, ``.npy``, PNG, or a streamed ``nav_msgs/OccupancyGrid``.

OccupancyGrid scaling: ``costmodel.ros.outputs.occupancy_values`` (docs/api.md), with
``free = 1`` (the lowest cost of easy terrain, thesis Eq. 6-10) and ``lethal = c_max = 10``
(the Eq. 9 bound) by default; unknown (NaN) cells become −1. Rows run from the bottom row
up, x fastest, the same order as OccupancyGrid's ``data`` from its origin (the lower-left
corner). The other ROS formats are ``costmodel.ros.outputs``' messages as they are.

The JSON formats are written a block of rows at a time (:func:`json_with_data`), so a large
costmap never exists as one Python list or one JSON string; a PNG draws at most
:data:`PNG_MAX_SIDE` cells per side (the figure is ~550 pixels wide).
"""

from __future__ import annotations

import io
import json
import math
import threading
from collections.abc import Iterable, Iterator

import numpy as np

from costmodel import TerrainMap
from costmodel.ros.outputs import FREE_COST, LETHAL_COST, occupancy_values
from planner.geometry import GridGeometry

PNG_MAX_SIDE = 1024
ROWS_PER_CHUNK = 64
_RENDER_LOCK = threading.Lock()  # pyplot keeps global state: one figure at a time


def rows_with_nulls(costs: np.ndarray) -> list[list[float | None]]:
    """Nested rows, NaN as None (JSON null)."""
    values = costs.astype(object)
    values[np.isnan(costs)] = None
    return values.tolist()


def json_with_data(head: dict, pieces: Iterable[str]) -> Iterator[bytes]:
    """The JSON object ``head`` plus a key ``data`` whose array is the concatenation of
    ``pieces`` (each a comma-separated run of JSON values), as bytes chunks."""
    opening = json.dumps(head)[:-1]
    yield (opening + (", " if head else "") + '"data": [').encode()
    first = True
    for piece in pieces:
        if piece:
            yield (piece if first else ", " + piece).encode()
            first = False
    yield b"]}"


def row_pieces(costs: np.ndarray) -> Iterator[str]:
    """The rows of ``costs`` (null for NaN) as JSON, a block of rows at a time."""
    for start in range(0, costs.shape[0], ROWS_PER_CHUNK):
        yield json.dumps(rows_with_nulls(costs[start:start + ROWS_PER_CHUNK]))[1:-1]


def npy_bytes(costs: np.ndarray) -> bytes:
    buffer = io.BytesIO()
    np.save(buffer, costs, allow_pickle=False)
    return buffer.getvalue()


def occupancy_head(costs: np.ndarray, grid: GridGeometry) -> dict:
    """A nav_msgs/OccupancyGrid message of ``costs`` on ``grid`` as rosbridge JSON, without
    ``data`` (the fields of ``costmodel.ros.outputs.occupancy_grid_message``)."""
    height, width = costs.shape
    return {"header": {"stamp": {"sec": 0, "nanosec": 0}, "frame_id": grid.frame},
            "info": {"map_load_time": {"sec": 0, "nanosec": 0}, "resolution": grid.resolution,
                     "width": width, "height": height,
                     "origin": {"position": {"x": grid.origin_x, "y": grid.origin_y, "z": 0.0},
                                "orientation": {"x": 0.0, "y": 0.0, "z": 0.0, "w": 1.0}}}}


def occupancy_pieces(costs: np.ndarray, free: float = FREE_COST, lethal: float = LETHAL_COST,
                     stuck: np.ndarray | None = None) -> Iterator[str]:
    """OccupancyGrid ``data`` (bottom row first, x fastest) as JSON, a block of rows at a time;
    ``stuck`` [H, W]: cells lethal (100) besides (``lethal_p``'s, ``costmodel.ros.outputs.lethal_cells``)."""
    for start in range(0, costs.shape[0], ROWS_PER_CHUNK):
        rows = slice(start, start + ROWS_PER_CHUNK)
        values = occupancy_values(costs[rows], free, lethal, None if stuck is None else stuck[rows])
        yield json.dumps(values.ravel().tolist())[1:-1]


def png_bytes(costs: np.ndarray, grid: GridGeometry, title: str) -> bytes:
    """The costmap drawn over its grid's area (row 0 at the bottom) with a colour bar."""
    from costmodel import render

    step = max(1, math.ceil(max(costs.shape) / PNG_MAX_SIDE))  # nearest-neighbour, as imshow draws it
    shown = np.ascontiguousarray(costs[::step, ::step])
    area = TerrainMap({"cost": shown}, grid.resolution * step, grid.origin_x, grid.origin_y, grid.frame)
    with _RENDER_LOCK:
        fig, (ax,) = render.panels(1)
        render.draw_grid(ax, shown, area, title, cmap="magma", label="cost")
        buffer = io.BytesIO()
        fig.tight_layout()
        fig.savefig(buffer, format="png", dpi=110)
        render.plt.close(fig)
    return buffer.getvalue()
