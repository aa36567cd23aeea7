"""The 2.5D terrain map: named float32 layers on a regular grid of square cells.

Conventions (SPEC §3, docs/formats.md):

* arrays are ``[H, W]``, row-major, x (columns) fastest;
* cell ``(row 0, col 0)`` is the lower-left corner of the map: rows grow with y, columns with x;
* the centre of cell ``(row, col)`` is ``x = origin_x + (col + 0.5) * resolution``,
  ``y = origin_y + (row + 0.5) * resolution`` (metres, in ``frame``);
* ``elevation`` is in metres, ``a`` and ``b`` are Lab colour channels; NaN means unknown.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, field

import numpy as np

from costmodel.errors import MapError

ELEVATION = "elevation"


@dataclass
class TerrainMap:
    """Named layers of one shape on a grid with square cells of ``resolution`` metres."""

    layers: dict[str, np.ndarray]
    resolution: float
    origin_x: float = 0.0
    origin_y: float = 0.0
    frame: str = "map"
    _shape: tuple[int, int] = field(init=False, repr=False)

    def __post_init__(self) -> None:
        if not self.layers:
            raise MapError("a map needs at least one layer")
        if not (np.isfinite(self.resolution) and self.resolution > 0):
            raise MapError(f"map resolution must be a positive number of metres, got {self.resolution}")
        if not (np.isfinite(self.origin_x) and np.isfinite(self.origin_y)):
            raise MapError("map origin must be finite")
        layers: dict[str, np.ndarray] = {}
        shape: tuple[int, int] | None = None
        for name, values in self.layers.items():
            array = np.ascontiguousarray(values, dtype=np.float32)
            if array.ndim != 2 or 0 in array.shape:
                raise MapError(f"layer {name!r} must be a non-empty 2-D array, got shape {array.shape}")
            if shape is None:
                shape = array.shape
            elif array.shape != shape:
                raise MapError(f"layer {name!r} has shape {array.shape}, other layers have {shape}")
            layers[str(name)] = array
        self.layers = layers
        self.resolution = float(self.resolution)
        self.origin_x = float(self.origin_x)
        self.origin_y = float(self.origin_y)
        self.frame = str(self.frame)
        self._shape = shape  # type: ignore[assignment]

    @property
    def shape(self) -> tuple[int, int]:
        """``(H, W)`` in cells."""
        return self._shape

    @property
    def channels(self) -> list[str]:
        """Layer names in insertion order."""
        return list(self.layers)

    @property
    def size_m(self) -> tuple[float, float]:
        """``(width, height)`` of the mapped area in metres."""
        return self._shape[1] * self.resolution, self._shape[0] * self.resolution

    def layer(self, name: str) -> np.ndarray:
        """One layer; a clear error names the missing layer and those present."""
        try:
            return self.layers[name]
        except KeyError:
            raise MapError(f"map has no layer {name!r} (layers: {', '.join(self.layers)})") from None

    def stack(self, channels: Sequence[str]) -> np.ndarray:
        """The listed layers as one float32 array ``[C, H, W]`` in the given order."""
        return np.stack([self.layer(name) for name in channels])

    def cell_centers(self, rows: np.ndarray, cols: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """World ``(x, y)`` in metres of the centres of cells ``(rows, cols)``."""
        rows = np.asarray(rows, dtype=np.float64)
        cols = np.asarray(cols, dtype=np.float64)
        return (self.origin_x + (cols + 0.5) * self.resolution,
                self.origin_y + (rows + 0.5) * self.resolution)

    def world_to_cell(self, x: np.ndarray | float, y: np.ndarray | float) -> tuple[np.ndarray, np.ndarray]:
        """Integer ``(rows, cols)`` of the cells holding world points ``(x, y)``; may lie off the map."""
        cols = np.floor((np.asarray(x, dtype=np.float64) - self.origin_x) / self.resolution).astype(np.int64)
        rows = np.floor((np.asarray(y, dtype=np.float64) - self.origin_y) / self.resolution).astype(np.int64)
        return rows, cols

    def contains_cell(self, rows: np.ndarray, cols: np.ndarray) -> np.ndarray:
        """Boolean mask: which ``(rows, cols)`` lie on the map."""
        rows = np.asarray(rows)
        cols = np.asarray(cols)
        return (rows >= 0) & (rows < self._shape[0]) & (cols >= 0) & (cols < self._shape[1])

    def require_known(self, name: str = ELEVATION) -> None:
        """Raise when layer ``name`` is missing or holds no known cell at all."""
        if np.isnan(self.layer(name)).all():
            raise MapError(f"layer {name!r} is unknown (NaN) in every cell")

