"""The 2.5D terrain map: named float32 layers on a regular grid of square cells.

Conventions (SPEC §3, docs/formats.md):

* arrays are ``[H, W]``, row-major, x (columns) fastest;
* cell ``(row 0, col 0)`` is the lower-left corner of the map: rows grow with y, columns with x;
* the centre of cell ``(row, col)`` is ``x = origin_x + (col + 0.5) * resolution``,
  ``y = origin_y + (row + 0.5) * resolution`` (metres, in ``frame``); the arithmetic is
  :class:`planner.geometry.GridGeometry`'s (:attr:`TerrainMap.geometry`), the planner's too;
* ``elevation`` is in metres, ``a`` and ``b`` are Lab colour channels; NaN means unknown.

Every map is validated when it is built, whatever its source (docs/formats.md, "What a map
may hold"): the cell budget (``costmodel.core.budget``), a resolution in
[:data:`MIN_RESOLUTION`, :data:`MAX_RESOLUTION`] m, an origin within ±:data:`MAX_ABS_ORIGIN`
m, a frame and layer names of printable text, and no infinite cell value (a value beyond
float32's range becomes infinite in a float32 layer, so it is refused too; NaN is unknown).
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass, field

import numpy as np

from costmodel.core.budget import check_map_cells
from costmodel.core.errors import MapError
from costmodel.core.text import MAX_LABEL, check_text
from planner.geometry import GridGeometry  # the one planner module costmodel.core may import

ELEVATION = "elevation"
MIN_RESOLUTION, MAX_RESOLUTION = 1e-4, 1e3   # metres per cell: 0.1 mm to 1 km
MAX_ABS_ORIGIN = 1e9                          # metres (the Earth's circumference is 4e7)
MAX_NAME_LENGTH = MAX_LABEL                   # characters of a frame or layer name


def check_name(name: object, what: str) -> str:
    """``name`` as a str of 1-:data:`MAX_NAME_LENGTH` printable characters (no control
    characters such as NUL, which HDF5 cannot store, nor unpaired surrogates)."""
    return check_text(name, what, MAX_NAME_LENGTH, min_length=1, error=MapError)


def _real(value: object, what: str) -> float:
    if isinstance(value, bool):
        raise MapError(f"{what} must be a number, got {value!r}")
    try:
        return float(value)  # type: ignore[arg-type]  # any object: what float() refuses is caught below
    except (TypeError, ValueError):
        raise MapError(f"{what} must be a number, got {value!r}") from None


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
        resolution = _real(self.resolution, "map resolution")
        if not MIN_RESOLUTION <= resolution <= MAX_RESOLUTION:  # also NaN
            raise MapError(f"map resolution must be {MIN_RESOLUTION:g} to {MAX_RESOLUTION:g} metres, got {resolution}")
        origin = (_real(self.origin_x, "map origin_x"), _real(self.origin_y, "map origin_y"))
        if not all(math.isfinite(v) and abs(v) <= MAX_ABS_ORIGIN for v in origin):
            raise MapError(f"map origin must be finite and within ±{MAX_ABS_ORIGIN:g} m, got {origin}")
        self.frame = check_name(self.frame, "map frame")
        names = [check_name(name, "layer name") for name in self.layers]
        if bad := next((name for name in names if "/" in name or name == "."), None):
            raise MapError(f"layer name {bad!r} must not contain '/' or be '.'")
        arrays = [value if isinstance(value, np.ndarray) else np.asarray(value) for value in self.layers.values()]
        shape = arrays[0].shape
        for name, array in zip(names, arrays):
            if array.ndim != 2 or 0 in array.shape:
                raise MapError(f"layer {name!r} must be a non-empty 2-D array, got shape {array.shape}")
            if array.shape != shape:
                raise MapError(f"layer {name!r} has shape {array.shape}, other layers have {shape}")
        check_map_cells(shape[0], shape[1], "map", layers=len(arrays))
        layers: dict[str, np.ndarray] = {}
        for name, array in zip(names, arrays):
            with np.errstate(over="ignore"):  # beyond float32's range becomes inf: refused below
                try:
                    layer = np.ascontiguousarray(array, dtype=np.float32)
                except (TypeError, ValueError):
                    raise MapError(f"layer {name!r} must hold numbers, got {array.dtype}") from None
            if np.isinf(layer).any():
                raise MapError(f"layer {name!r} holds infinite values or values beyond float32's range "
                               f"(±3.4e38); unknown cells are NaN")
            layers[name] = layer
        self.layers = layers
        self.resolution = resolution
        self.origin_x, self.origin_y = origin
        self._shape = shape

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

    @property
    def geometry(self) -> GridGeometry:
        """Where the grid lies in the world (resolution, origin, frame): the one place the map
        convention is written, shared with the planner (``planner.plan_world``)."""
        return GridGeometry(self.resolution, self.origin_x, self.origin_y, self.frame)

    def cell_centers(self, rows: np.ndarray, cols: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """World ``(x, y)`` in metres of the centres of cells ``(rows, cols)``."""
        return self.geometry.cell_centers(rows, cols)

    def world_to_cell(self, x: np.ndarray | float, y: np.ndarray | float) -> tuple[np.ndarray, np.ndarray]:
        """Integer ``(rows, cols)`` of the cells holding world points ``(x, y)``; may lie off the map."""
        return self.geometry.world_to_cell(x, y)

    def contains_cell(self, rows: np.ndarray, cols: np.ndarray) -> np.ndarray:
        """Boolean mask: which ``(rows, cols)`` lie on the map."""
        return self.geometry.contains_cell(self._shape, rows, cols)

    def require_known(self, name: str = ELEVATION) -> None:
        """Raise when layer ``name`` is missing or holds no known cell at all."""
        if np.isnan(self.layer(name)).all():
            raise MapError(f"layer {name!r} is unknown (NaN) in every cell")

