"""Map importers: grid_map messages (bag, rosbridge JSON), Terrex native JSON, point clouds,
heightmap PNGs, Terrex HDF5 map and run files.

:func:`import_map` picks the importer by the file's content (``costmodel.io.importers.sniff``),
by its suffix when the content says nothing, or as asked; docs/formats.md documents each
conversion's conventions.
"""

from __future__ import annotations

import math
import os
from pathlib import Path

import numpy as np

from costmodel.core.budget import check_input_values
from costmodel.core.errors import FormatError, TerrexError
from costmodel.core.resample import same_grid
from costmodel.io.importers.binning import bin_max, resample_max
from costmodel.io.importers.heightmap import heightmap_from_png
from costmodel.io.importers.native import is_native_map, native_map, native_map_from_json
from costmodel.io.importers.pointcloud import pointcloud_to_map, read_pcd
from costmodel.io.importers.sniff import FORMAT_SUFFIXES, SUFFIX_FORMATS, read_head, sniff
from costmodel.io.json_input import parse_json
from costmodel.io.npyfile import read_npy
from costmodel.core.robots import DEFAULT_RESOLUTION
from costmodel.core.run import Run
from costmodel.core.terrain_map import TerrainMap

FORMATS = tuple(FORMAT_SUFFIXES)
SUFFIXES = tuple(SUFFIX_FORMATS)


def map_format(path: str | os.PathLike) -> str:
    """The format of map file ``path`` (a name of :data:`FORMATS`): from its content, else from
    its suffix; :class:`FormatError` when neither says."""
    path = Path(path)
    found = sniff(read_head(path)) or SUFFIX_FORMATS.get(path.suffix.lower())
    if found is None:
        raise FormatError(f"unknown map format {path.suffix.lower() or '(no suffix)'!r} "
                          f"(known: {' '.join(SUFFIXES)})")
    return found


def import_map(path: str | os.PathLike, *, resolution: float | None = None,
               height_scale: float | None = None, format: str | None = None) -> TerrainMap:
    """Read any supported map source, its format chosen by content (:func:`map_format`: a
    suffix still works) or given as ``format`` (a name of :data:`FORMATS`).

    * ``bag`` (ROS 1, last ``grid_map_msgs/GridMap``), ``json`` (a rosbridge GridMap or a Terrex
      native map), ``hdf5`` (Terrex map or run file): kept at their own resolution, or resampled
      to the maximal elevation per cell of a coarser ``resolution``;
    * ``pcd`` and ``npy`` (a float ``[N, 3]`` x y z or ``[N, 6]`` x y z r g b array, no
      pickles): binned at ``resolution`` (default 0.075 m);
    * ``png``: one pixel per cell of ``resolution`` metres (required), grey × ``height_scale``
      metres (default 1).
    """
    path = Path(path)
    if format is not None and format not in FORMATS:
        raise FormatError(f"unknown map format {format!r} (known: {', '.join(FORMATS)})")
    if not path.exists():
        raise FormatError(f"{path}: no such file")
    if path.is_dir():
        raise FormatError(f"{path}: is a directory, expected a file")
    try:
        return _import(path, format or map_format(path), resolution, height_scale)
    except TerrexError as exc:
        if str(exc).startswith(str(path)):
            raise
        raise type(exc)(f"{path}: {exc}") from None


def _import(path: Path, kind: str, resolution: float | None, height_scale: float | None) -> TerrainMap:
    if height_scale is not None and kind != "png":
        raise TerrexError("--height-scale applies to PNG heightmaps only")
    if kind == "png":
        if resolution is None:
            raise TerrexError("a heightmap PNG needs its resolution (metres per pixel)")
        return heightmap_from_png(path, resolution, 1.0 if height_scale is None else height_scale)
    if kind in ("pcd", "npy"):
        points = read_pcd(path) if kind == "pcd" else _read_points_npy(path)
        rgb_scale = 255.0 if kind == "pcd" else None
        return pointcloud_to_map(points, DEFAULT_RESOLUTION if resolution is None else resolution,
                                 rgb_scale=rgb_scale)
    if kind == "bag":
        from costmodel.ros.gridmap import gridmap_from_bag  # (imported here: see map_from_json)
        terrain = gridmap_from_bag(path)
    elif kind == "json":
        terrain = map_from_json(_read_json(path))
    else:
        from costmodel.io.h5files import read_map
        terrain = read_map(path)
    if resolution is not None and not same_grid(resolution, terrain.resolution):
        terrain = resample_max(terrain, resolution)
    return terrain


def read_map_source(path: str | os.PathLike) -> tuple[TerrainMap, Run | None]:
    """The map of a Terrex map or run file (HDF5), or of a JSON map (native or grid_map), as the
    commands that score maps take them; for a run file also its run (None otherwise)."""
    from costmodel.io.h5files import RUN_FORMAT, file_format, read_map, read_run

    path = Path(path)
    if not path.is_file():
        raise FormatError(f"{path}: no such file" if not path.exists() else f"{path}: is a directory, expected a file")
    # content, else suffix; else HDF5, whose reader says what the file is not
    kind = sniff(read_head(path)) or SUFFIX_FORMATS.get(path.suffix.lower(), "hdf5")
    if kind == "json":
        return import_map(path, format="json"), None
    if kind != "hdf5":
        raise FormatError(f"{path}: a {kind} file; this takes a Terrex map or run file (HDF5) or a JSON map "
                          f"(convert it first: terrex map import)")
    if file_format(path) == RUN_FORMAT:
        run = read_run(path)
        return run.map, run
    return read_map(path), None


def map_from_json(payload: object) -> TerrainMap:
    """A map from a decoded JSON value: a rosbridge ``grid_map_msgs/GridMap`` (bare or in its
    envelope) or a Terrex native map, told apart by their fields."""
    # costmodel.ros (this layer) reads this package's colour and binning helpers, which runs this
    # __init__ first: importing it at module level would leave costmodel.ros.gridmap half-loaded
    from costmodel.ros.gridmap import gridmap_from_json, is_gridmap_message

    if is_gridmap_message(payload):
        return gridmap_from_json(payload)
    if is_native_map(payload):
        return native_map_from_json(payload)
    raise FormatError("a JSON map must be an object: a Terrex map {resolution, origin, frame, layers} "
                      "or a grid_map_msgs/GridMap message")


def _read_json(path: Path) -> object:
    """The JSON value of ``path`` (``parse_json``: a FormatError naming it for invalid or too
    deeply nested JSON, never a RecursionError)."""
    return parse_json(path.read_bytes(), str(path))


def _check_points_shape(shape: tuple[int, ...]) -> None:
    if len(shape) != 2 or shape[1] not in (3, 6):
        raise FormatError(f"a point cloud .npy must be a numeric [N, 3] (x y z) or [N, 6] (x y z r g b) array, "
                          f"got shape {shape}")
    check_input_values(float(math.prod(shape)), f".npy of shape {shape}")


def _read_points_npy(path: Path) -> np.ndarray:
    """The ``[N, 3|6]`` array of a .npy file, its header checked (against the input budget
    too) before the data are read."""
    return read_npy(path, _check_points_shape)


__all__ = ["FORMATS", "SUFFIXES", "bin_max", "heightmap_from_png", "import_map", "is_native_map", "map_format",
           "map_from_json", "native_map", "native_map_from_json", "pointcloud_to_map", "read_map_source", "read_pcd",
           "resample_max"]
