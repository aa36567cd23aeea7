"""``sensor_msgs/PointCloud2`` messages → points, and many clouds → one 2.5D map.

A cloud's points are read through a numpy view of its ``data`` laid out by ``fields``
(``name``, ``offset``, ``datatype``, ``count``), ``point_step``, ``row_step`` and
``is_bigendian``; ``x``, ``y``, ``z`` are required; colour comes from a packed ``rgb`` /
``rgba`` field (float32 bits or uint32, ``0x00RRGGBB``, as PCL writes it) or from ``r``,
``g``, ``b`` fields. Clouds are binned exactly as point-cloud files are
(``costmodel.io.importers.pointcloud_to_map``: maximal z per cell of a world-aligned grid, Lab
``a``, ``b`` of the highest point's colour); many clouds are reduced cloud by cloud to the
highest point per cell so that a long recording never holds all its points at once.
"""

from __future__ import annotations

import numpy as np

from costmodel.core.budget import check_map_cells
from costmodel.core.errors import FormatError
from costmodel.io.importers.binning import bin_max
from costmodel.io.importers.colour import unpack_rgb
from costmodel.io.importers.pointcloud import pointcloud_to_map
from costmodel.core.terrain_map import ELEVATION, TerrainMap

# PointField datatypes (sensor_msgs/PointField constants) as numpy kinds
_DATATYPES = {1: "i1", 2: "u1", 3: "i2", 4: "u2", 5: "i4", 6: "u4", 7: "f4", 8: "f8"}
# points kept before they are reduced to the highest point per cell
_REDUCE_AT = 4_000_000


def cloud_points(message, where: str) -> np.ndarray:
    """The points of one PointCloud2 as float64 ``[N, 3]`` (x y z) or ``[N, 6]`` (x y z r g b,
    0-255), in the cloud's frame; points with a non-finite coordinate are dropped.

    The declared ``height × width`` is checked against the cell budget (an organised cloud is
    an image of that size) and against the data actually present before any view is made.
    """
    height, width = int(message.height), int(message.width)
    step, row_step = int(message.point_step), int(message.row_step)
    if height * width == 0:
        return np.empty((0, 3))
    check_map_cells(height, width, f"{where}: PointCloud2 height x width")
    data = np.asarray(message.data, dtype=np.uint8)
    if step <= 0 or row_step < width * step or data.size < (height - 1) * row_step + width * step:
        raise FormatError(f"{where}: PointCloud2 declares {height} x {width} points of {step} bytes "
                          f"(row_step {row_step}) but holds {data.size} bytes")
    order = ">" if message.is_bigendian else "<"
    names, formats, offsets = [], [], []
    for field in message.fields:
        kind = _DATATYPES.get(int(field.datatype))
        count = max(1, int(field.count))
        if kind is None or field.name in names:
            continue
        size = np.dtype(kind).itemsize * count
        if int(field.offset) + size > step:
            raise FormatError(f"{where}: PointCloud2 field {field.name!r} lies past the point_step of {step} bytes")
        names.append(field.name)
        formats.append(np.dtype(order + kind) if count == 1 else (np.dtype(order + kind), (count,)))
        offsets.append(int(field.offset))
    missing = [axis for axis in "xyz" if axis not in names]
    if missing:
        raise FormatError(f"{where}: PointCloud2 has no field {missing[0]!r} (fields: {', '.join(names) or 'none'})")
    layout = np.dtype({"names": names, "formats": formats, "offsets": offsets, "itemsize": step})
    table = np.ndarray((height, width), dtype=layout, buffer=data, strides=(row_step, step)).ravel()

    def column(name: str) -> np.ndarray:
        values = np.asarray(table[name])
        return (values if values.ndim == 1 else values[:, 0]).astype(np.float64)

    xyz = [column(axis) for axis in "xyz"]
    colour = None
    packed = next((name for name in ("rgb", "rgba") if name in names), None)
    if packed is not None:
        values = np.asarray(table[packed])
        colour = unpack_rgb(values if values.ndim == 1 else values[:, 0]) * 255.0
    elif all(channel in names for channel in "rgb"):
        colour = np.stack([column(channel) for channel in "rgb"], axis=1)
    points = np.column_stack(xyz if colour is None else xyz + [colour])
    return points[np.isfinite(points[:, :3]).all(axis=1)]


class CloudAccumulator:
    """Clouds (already in the world frame) gathered into one map at ``resolution`` m.

    Each added cloud is kept as its points until ``_REDUCE_AT`` points are held; then they are
    reduced to one sample per cell (the highest point, at the cell's centre, with its colour),
    which the final binning puts back into the same cell. Colour is kept only when every
    cloud has it.
    """

    def __init__(self, resolution: float, where: str) -> None:
        self.resolution = resolution
        self.where = where
        self.parts: list[np.ndarray] = []
        self.held = 0
        self.coloured = True
        self.clouds = 0

    def add(self, points: np.ndarray) -> None:
        """One cloud's world points ``[N, 3]`` or ``[N, 6]``."""
        if points.shape[0] == 0:
            return
        self.clouds += 1
        self.coloured &= points.shape[1] == 6
        self.parts.append(points)
        self.held += points.shape[0]
        if self.held > _REDUCE_AT:
            self.parts = [self._reduced()]
            self.held = self.parts[0].shape[0]

    def _points(self) -> np.ndarray:
        columns = 6 if self.coloured else 3
        return np.concatenate([part[:, :columns] for part in self.parts])

    def _check(self, points: np.ndarray) -> None:
        cols = np.floor(points[:, 0] / self.resolution)
        rows = np.floor(points[:, 1] / self.resolution)
        check_map_cells(rows.max() - rows.min() + 1, cols.max() - cols.min() + 1,
                        f"{self.where}: the point clouds at {self.resolution:g} m cells")

    def _reduced(self) -> np.ndarray:
        points = self._points()
        self._check(points)
        values = {c: points[:, 3 + k] for k, c in enumerate("rgb")} if points.shape[1] == 6 else None
        grid = bin_max(points[:, 0], points[:, 1], points[:, 2], self.resolution, values=values)
        rows, cols = np.nonzero(np.isfinite(grid.layer(ELEVATION)))
        x, y = grid.cell_centers(rows, cols)
        columns = [x, y, grid.layer(ELEVATION)[rows, cols].astype(np.float64)]
        if values is not None:
            columns += [grid.layer(c)[rows, cols].astype(np.float64) for c in "rgb"]
        return np.column_stack(columns)

    def map(self, frame: str) -> TerrainMap:
        """The map of every point added (elevation, and a, b when all clouds had colour)."""
        if not self.parts:
            raise FormatError(f"{self.where}: the point cloud(s) hold no points")
        points = self._points()
        self._check(points)
        return pointcloud_to_map(points, self.resolution, frame=frame, rgb_scale=255.0)
