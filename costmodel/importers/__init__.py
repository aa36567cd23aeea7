"""Map importers: grid_map messages (bag, rosbridge JSON), point clouds, heightmap PNGs.

:func:`import_map` picks the importer by file suffix; docs/formats.md documents each
conversion's conventions.
"""

from __future__ import annotations

import json
import math
import os
from pathlib import Path

import numpy as np

from costmodel.budget import check_input_values
from costmodel.errors import FormatError, TerrexError
from costmodel.importers.binning import bin_max, resample_max
from costmodel.importers.gridmap import gridmap_from_bag, gridmap_from_json, is_gridmap_message
from costmodel.importers.heightmap import heightmap_from_png
from costmodel.importers.pointcloud import pointcloud_to_map, read_pcd
from costmodel.npyfile import read_npy
from costmodel.robots import DEFAULT_RESOLUTION
from costmodel.terrain_map import TerrainMap

SUFFIXES = (".bag", ".json", ".pcd", ".npy", ".png", ".h5", ".hdf5")


def import_map(path: str | os.PathLike, *, resolution: float | None = None,
               height_scale: float | None = None) -> TerrainMap:
    """Read any supported map source, chosen by suffix.

    * ``.bag`` (ROS 1, last ``grid_map_msgs/GridMap``), ``.json`` (rosbridge GridMap),
      ``.h5``/``.hdf5`` (Terrex map or run file): kept at their own resolution, or resampled
      to the maximal elevation per cell of a coarser ``resolution``;
    * ``.pcd`` and ``.npy`` (a float ``[N, 3]`` x y z or ``[N, 6]`` x y z r g b array, no
      pickles): binned at ``resolution`` (default 0.075 m);
    * ``.png``: one pixel per cell of ``resolution`` metres (required), grey × ``height_scale``
      metres (default 1).
    """
    path = Path(path)
    suffix = path.suffix.lower()
    if suffix not in SUFFIXES:
        raise FormatError(f"{path}: unknown map format {suffix or '(no suffix)'!r} "
                          f"(known: {' '.join(SUFFIXES)})")
    if not path.exists():
        raise FormatError(f"{path}: no such file")
    if path.is_dir():
        raise FormatError(f"{path}: is a directory, expected a file")
    try:
        return _import(path, suffix, resolution, height_scale)
    except TerrexError as exc:
        if str(exc).startswith(str(path)):
            raise
        raise type(exc)(f"{path}: {exc}") from None


def _import(path: Path, suffix: str, resolution: float | None, height_scale: float | None) -> TerrainMap:
    if height_scale is not None and suffix != ".png":
        raise TerrexError("--height-scale applies to PNG heightmaps only")
    if suffix == ".png":
        if resolution is None:
            raise TerrexError("a heightmap PNG needs its resolution (metres per pixel)")
        return heightmap_from_png(path, resolution, 1.0 if height_scale is None else height_scale)
    if suffix in (".pcd", ".npy"):
        points = read_pcd(path) if suffix == ".pcd" else _read_points_npy(path)
        rgb_scale = 255.0 if suffix == ".pcd" else None
        return pointcloud_to_map(points, DEFAULT_RESOLUTION if resolution is None else resolution,
                                 rgb_scale=rgb_scale)
    if suffix == ".bag":
        terrain = gridmap_from_bag(path)
    elif suffix == ".json":
        terrain = gridmap_from_json(_read_json(path))
    else:
        from costmodel.h5files import read_map
        terrain = read_map(path)
    if resolution is not None and abs(resolution - terrain.resolution) > 1e-9 * terrain.resolution:
        terrain = resample_max(terrain, resolution)
    return terrain


def _read_json(path: Path) -> dict:
    try:
        message = json.loads(path.read_text(encoding="utf-8"))
    except (UnicodeDecodeError, json.JSONDecodeError) as exc:
        raise FormatError(f"not valid JSON ({exc})") from None
    return message


def _check_points_shape(shape: tuple[int, ...]) -> None:
    if len(shape) != 2 or shape[1] not in (3, 6):
        raise FormatError(f"a point cloud .npy must be a numeric [N, 3] (x y z) or [N, 6] (x y z r g b) array, "
                          f"got shape {shape}")
    check_input_values(float(math.prod(shape)), f".npy of shape {shape}")


def _read_points_npy(path: Path) -> np.ndarray:
    """The ``[N, 3|6]`` array of a .npy file, its header checked (against the input budget
    too) before the data are read."""
    return read_npy(path, _check_points_shape)


__all__ = ["SUFFIXES", "bin_max", "gridmap_from_bag", "gridmap_from_json", "heightmap_from_png",
           "import_map", "is_gridmap_message", "pointcloud_to_map", "read_pcd", "resample_max"]
