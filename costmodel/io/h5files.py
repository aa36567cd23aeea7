"""HDF5 map files and run files (SPEC §3, docs/formats.md), read and written with h5py.

Readers validate everything they return and name the missing or malformed field in a
:class:`FormatError`. They open only self-contained files (``costmodel.io.h5safety``) and check
every declared shape against the cell budget (``costmodel.core.budget``) before reading a
dataset. Writers go through a temporary file and an atomic rename so that a crash never
leaves half a file under the final name.
"""

from __future__ import annotations

import math
import os
from collections.abc import Callable, Mapping
from dataclasses import dataclass, field
from pathlib import Path

import h5py
import numpy as np

from costmodel.io.atomic import write_atomically
from costmodel.core.budget import check_input_values, check_map_cells, check_output_values, check_poses
from costmodel.core.errors import FormatError, MapError
from costmodel.io.h5safety import open_self_contained, read_array
from costmodel.core.run import COST_METHODS, TRAJECTORY_FIELDS, Run, Trajectory
from costmodel.core.terrain_map import ELEVATION, TerrainMap

FORMAT_VERSION = 1
MAP_FORMAT = "terrex-map"
RUN_FORMAT = "terrex-run"


# --- low level -------------------------------------------------------------------------------

def write_h5(path: str | os.PathLike, fill: Callable[[h5py.File], None]) -> Path:
    """Create HDF5 file ``path`` by calling ``fill`` on the open file, atomically
    (:func:`costmodel.io.atomic.write_atomically`).

    The file is built in memory (HDF5's ``core`` driver, as fast as a file here) and its image
    written with plain file I/O: a full disk is then an ``OSError`` of Python's ``write``, never
    a failed write inside libhdf5, whose state after one (an HDF5 file object half-flushed) once
    crashed the service at its next write."""
    with h5py.File(f"{os.fspath(path)}.in-memory", "w", driver="core", backing_store=False) as handle:
        fill(handle)
        handle.flush()
        image = handle.id.get_file_image()

    def write(tmp: Path) -> None:
        tmp.write_bytes(image)

    return write_atomically(path, write)


def _attr(obj: h5py.Group | h5py.Dataset, name: str, where: str) -> object:
    """The scalar attribute ``name`` of ``obj`` (its size checked before it is read)."""
    if name not in obj.attrs:
        raise FormatError(f"{where}: attribute {obj.name}@{name} is missing")
    shape = obj.attrs.get_id(name).shape
    if shape is None or math.prod(shape) != 1:
        raise FormatError(f"{where}: attribute {obj.name}@{name} must be a single value, got shape {shape}")
    value = obj.attrs[name]
    if isinstance(value, (str, bytes)):  # as read: numpy would widen a long text to 4 bytes a character
        return value
    return np.asarray(value).reshape(())[()]


def _attr_text(obj: h5py.Group | h5py.Dataset, name: str, where: str) -> str:
    value = _attr(obj, name, where)
    if isinstance(value, bytes):
        try:
            return value.decode("utf-8")
        except UnicodeDecodeError:
            raise FormatError(f"{where}: attribute {obj.name}@{name} is not UTF-8 text") from None
    return str(value)


def _float_attr(group: h5py.Group | h5py.Dataset, name: str, where: str) -> float:
    value = _attr(group, name, where)
    try:
        return float(value)
    except (TypeError, ValueError):
        raise FormatError(f"{where}: attribute {group.name}@{name} is not a number") from None


def _check_format(handle: h5py.File, expected: tuple[str, ...], where: str) -> str | None:
    """The root ``format`` attribute (None when absent); raise on a foreign or newer file."""
    if "format" not in handle.attrs:
        return None
    fmt = _attr_text(handle, "format", where)
    if fmt not in expected:
        raise FormatError(f"{where}: format is {fmt[:100]!r}, expected {' or '.join(map(repr, expected))}")
    version = _attr(handle, "version", where) if "version" in handle.attrs else None
    try:
        known = version is not None and int(version) == FORMAT_VERSION
    except (TypeError, ValueError, OverflowError):
        known = False
    if not known:
        raise FormatError(f"{where}: unsupported {fmt} version {version!r} (this Terrex reads version {FORMAT_VERSION})")
    return fmt


# --- maps ------------------------------------------------------------------------------------

def write_map_group(group: h5py.Group, terrain: TerrainMap) -> None:
    """Write ``terrain`` into ``group`` (the ``/map`` group of a map or run file)."""
    group.attrs["resolution"] = terrain.resolution
    group.attrs["origin_x"] = terrain.origin_x
    group.attrs["origin_y"] = terrain.origin_y
    group.attrs["frame"] = terrain.frame
    for name, values in terrain.layers.items():
        group.create_dataset(name, data=values, dtype=np.float32, compression="gzip",
                             compression_opts=1, shuffle=True)


def _map_layers(group: h5py.Group, where: str) -> dict[str, h5py.Dataset]:
    """The layer datasets of a ``/map`` group, their declared shapes checked (not yet read)."""
    layers: dict[str, h5py.Dataset] = {}
    for name, item in group.items():
        if not isinstance(item, h5py.Dataset):
            raise FormatError(f"{where}: {item.name} is a group, expected a 2-D float layer")
        if item.ndim != 2 or item.dtype.kind not in "iuf":
            raise FormatError(f"{where}: layer {item.name} must be a 2-D numeric array, got {item.dtype} {item.shape}")
        layers[name] = item
    if not layers:
        raise FormatError(f"{where}: {group.name} holds no layers")
    shapes = {item.shape for item in layers.values()}
    if len(shapes) > 1:
        raise FormatError(f"{where}: the layers of {group.name} have different shapes {sorted(shapes)}")
    rows, cols = shapes.pop()
    check_map_cells(rows, cols, f"{where}: {group.name}", layers=len(layers))
    return layers


def read_map_group(group: h5py.Group, where: str, layers: dict[str, h5py.Dataset] | None = None) -> TerrainMap:
    """Read and validate a ``/map`` group (of a file opened by ``open_self_contained``);
    ``layers``: its datasets as :func:`_map_layers` checked them, when the caller did."""
    datasets = _map_layers(group, where) if layers is None else layers
    frame = _attr_text(group, "frame", where) if "frame" in group.attrs else "map"
    geometry = [_float_attr(group, name, where) for name in ("resolution", "origin_x", "origin_y")]
    values = {name: read_array(item, where) for name, item in datasets.items()}
    try:
        terrain = TerrainMap(values, *geometry, frame)
    except MapError as exc:
        raise FormatError(f"{where}: {exc}") from None
    if all(np.isnan(layer).all() for layer in terrain.layers.values()):
        raise FormatError(f"{where}: every cell of every layer is unknown (NaN)")
    return terrain


def write_map(path: str | os.PathLike, terrain: TerrainMap) -> Path:
    """Write a map file (root attrs ``format="terrex-map"``, ``version=1``, one ``/map`` group)."""
    def fill(handle: h5py.File) -> None:
        handle.attrs["format"] = MAP_FORMAT
        handle.attrs["version"] = FORMAT_VERSION
        write_map_group(handle.create_group("map", track_order=True), terrain)
    return write_h5(path, fill)


def read_map(path: str | os.PathLike) -> TerrainMap:
    """Read the map of a map file, of a run file, or of any HDF5 file holding only a ``/map`` group."""
    where = str(path)
    with open_self_contained(path, where) as handle:
        _check_format(handle, (MAP_FORMAT, RUN_FORMAT), where)
        group = handle.get("map")
        if not isinstance(group, h5py.Group):
            raise FormatError(f"{where}: no /map group (not a Terrex map or run file)")
        return read_map_group(group, where)


# --- runs ------------------------------------------------------------------------------------

def write_run(path: str | os.PathLike, run: Run, *, truth: Mapping[str, TruthLayer] | None = None) -> Path:
    """Write a run file: map, trajectory and the adjusted per-pose costs; with ``truth``, also
    the simulator's expected cost of each method as ``/truth/<method>`` (:func:`write_truth_group`)."""
    def fill(handle: h5py.File) -> None:
        handle.attrs["format"] = RUN_FORMAT
        handle.attrs["version"] = FORMAT_VERSION
        handle.attrs["robot"] = run.robot
        handle.attrs["area"] = run.area
        handle.attrs["source"] = run.source
        write_map_group(handle.create_group("map", track_order=True), run.map)
        traj = handle.create_group("trajectory")
        for name in TRAJECTORY_FIELDS:
            traj.create_dataset(name, data=getattr(run.trajectory, name), dtype=np.float64)
        if run.trajectory.feet is not None:
            traj.create_dataset("feet", data=run.trajectory.feet, dtype=np.float64)
        costs = handle.create_group("costs", track_order=True)
        for method, values in run.costs.items():
            costs.create_dataset(method, data=values, dtype=np.float64).attrs["c_max"] = run.c_max
        if truth:
            write_truth_group(handle.create_group("truth", track_order=True), truth, run.map.shape)
    return write_h5(path, fill)


def _vector(group: h5py.Group, name: str, where: str) -> h5py.Dataset:
    """The 1-D numeric dataset ``group/name`` (not yet read)."""
    item = group.get(name)
    if item is None:
        raise FormatError(f"{where}: {group.name}/{name} is missing")
    if not isinstance(item, h5py.Dataset) or item.ndim != 1 or item.dtype.kind not in "iuf":
        raise FormatError(f"{where}: {group.name}/{name} must be a 1-D numeric array")
    return item


def _read_vector(item: h5py.Dataset, where: str, n: int) -> np.ndarray:
    if item.shape[0] != n:
        raise FormatError(f"{where}: {item.name} has {item.shape[0]} values, /trajectory/t has {n}")
    return read_array(item, where).astype(np.float64)


def file_format(path: str | os.PathLike) -> str | None:
    """The root ``format`` attribute of HDF5 file ``path`` (``"terrex-map"``, ``"terrex-run"``),
    None when it has none; the file must be self-contained and of a known format and version."""
    where = str(path)
    with open_self_contained(path, where) as handle:
        return _check_format(handle, (MAP_FORMAT, RUN_FORMAT), where)


def read_run(path: str | os.PathLike) -> Run:
    """Read and validate a run file; errors name the missing or malformed field.

    Every declared shape is checked before any dataset is read: the map against the cell
    budget, and the map, trajectory and costs together against the input budget."""
    where = str(path)
    with open_self_contained(path, where) as handle:
        fmt = _check_format(handle, (RUN_FORMAT,), where)
        if fmt is None:
            raise FormatError(f"{where}: not a Terrex run file (root attribute 'format' is missing)")
        for name in ("robot", "area", "source"):
            if name not in handle.attrs:
                raise FormatError(f"{where}: root attribute {name!r} is missing")
        attrs = {name: _attr_text(handle, name, where) for name in ("robot", "area", "source")}
        map_group = handle.get("map")
        if not isinstance(map_group, h5py.Group):
            raise FormatError(f"{where}: /map is missing")
        layers = _map_layers(map_group, where)
        if ELEVATION not in layers:
            raise FormatError(f"{where}: /map/{ELEVATION} is missing")
        traj = handle.get("trajectory")
        if not isinstance(traj, h5py.Group):
            raise FormatError(f"{where}: /trajectory is missing")
        fields = {name: _vector(traj, name, where) for name in TRAJECTORY_FIELDS}
        feet = traj.get("feet")
        if feet is not None and (not isinstance(feet, h5py.Dataset) or feet.dtype.kind not in "iuf"):
            raise FormatError(f"{where}: /trajectory/feet must be a numeric [N, F, 3] array")
        costs_group = handle.get("costs")
        if not isinstance(costs_group, h5py.Group) or not len(costs_group):
            raise FormatError(f"{where}: /costs holds no cost method")
        for method in costs_group:
            if method not in COST_METHODS:
                raise FormatError(f"{where}: /costs/{method} is not a known cost method ({', '.join(COST_METHODS)})")
        cost_items = {method: _vector(costs_group, method, where) for method in costs_group}
        declared = [item.size for item in (*layers.values(), *fields.values(), *cost_items.values())]
        check_input_values(float(sum(declared) + (feet.size if feet is not None else 0)), where)
        check_poses(float(fields["t"].shape[0]), f"{where}: /trajectory/t")

        terrain = read_map_group(map_group, where, layers)
        t = read_array(fields["t"], where).astype(np.float64)
        n = t.shape[0]
        if n == 0:
            raise FormatError(f"{where}: /trajectory/t is empty")
        if not np.all(np.isfinite(t)):
            raise FormatError(f"{where}: /trajectory/t must be finite (it holds NaN or infinite times)")
        if not np.all(np.diff(t) > 0):
            raise FormatError(f"{where}: /trajectory/t must be strictly increasing")
        values = {name: _read_vector(item, where, n) for name, item in fields.items() if name != "t"}
        feet_values = None
        if feet is not None:
            if feet.ndim != 3 or feet.shape[0] != n or feet.shape[2] != 3:
                raise FormatError(f"{where}: /trajectory/feet must be [N, F, 3] with N = {n}, got {feet.shape}")
            feet_values = read_array(feet, where).astype(np.float64)
        costs = {method: _read_vector(item, where, n) for method, item in cost_items.items()}
        c_max = [_float_attr(item, "c_max", where) for item in cost_items.values()][-1]
        try:  # the finite rules and the text bounds of core.run
            return Run(robot=attrs["robot"], area=attrs["area"], source=attrs["source"], map=terrain,
                       trajectory=Trajectory(t=t, feet=feet_values, **values), costs=costs, c_max=float(c_max))
        except FormatError as exc:
            raise FormatError(f"{where}: {exc}") from None


# --- ground truth (simulated runs only; never read by training) ------------------------------

@dataclass(frozen=True)
class TruthLayer:
    """``/truth/<method>``: float32 ``[H, W]`` or ``[K, H, W]``, the expected measured cost per
    cell (and heading bin k, centred on 2πk/K from +x, counter-clockwise), with its attributes
    (how it was computed: ``costmodel.sim.truth``)."""

    values: np.ndarray
    attrs: dict = field(default_factory=dict)


def write_truth_group(group: h5py.Group, truth: Mapping[str, TruthLayer], shape: tuple[int, int]) -> None:
    """Write each method's :class:`TruthLayer` into ``group`` (the ``/truth`` group)."""
    for method, layer in truth.items():
        values = np.asarray(layer.values, dtype=np.float32)
        if method not in COST_METHODS:
            raise FormatError(f"truth for unknown cost method {method!r} (known: {', '.join(COST_METHODS)})")
        if values.ndim not in (2, 3) or values.shape[-2:] != tuple(shape):
            raise FormatError(f"truth {method!r} has shape {values.shape}, expected [H, W] or [K, H, W] "
                              f"with H, W = {tuple(shape)}")
        dataset = group.create_dataset(method, data=values, dtype=np.float32, compression="gzip",
                                       compression_opts=1, shuffle=True)
        for key, value in layer.attrs.items():
            dataset.attrs[key] = value


def read_truth(path: str | os.PathLike) -> dict[str, TruthLayer]:
    """The ``/truth/<method>`` layers of a run file ({} when it has none), validated: known
    methods, float arrays ``[H, W]`` or ``[K, H, W]`` over the file's map, within the cell budget."""
    where = str(path)
    with open_self_contained(path, where) as handle:
        _check_format(handle, (RUN_FORMAT,), where)
        group = handle.get("truth")
        if group is None:
            return {}
        if not isinstance(group, h5py.Group):
            raise FormatError(f"{where}: /truth must be a group")
        map_group = handle.get("map")
        first = next(iter(map_group.values()), None) if isinstance(map_group, h5py.Group) else None
        if not isinstance(first, h5py.Dataset) or first.ndim != 2:
            raise FormatError(f"{where}: /truth needs a /map with 2-D layers")
        out: dict[str, TruthLayer] = {}
        for method, item in group.items():
            if method not in COST_METHODS:
                raise FormatError(f"{where}: /truth/{method} is not a known cost method ({', '.join(COST_METHODS)})")
            if not isinstance(item, h5py.Dataset) or item.ndim not in (2, 3) or \
                    not np.issubdtype(item.dtype, np.floating) or item.shape[-2:] != first.shape:
                raise FormatError(f"{where}: /truth/{method} must be a float [H, W] or [K, H, W] array over "
                                  f"the map's {first.shape[0]} x {first.shape[1]} cells")
            check_map_cells(item.shape[-2], item.shape[-1], f"{where}: /truth/{method}")
            check_output_values(float(np.prod(item.shape, dtype=np.float64)), f"{where}: /truth/{method}")
            out[method] = TruthLayer(values=read_array(item, f"{where}: /truth/{method}").astype(np.float32),
                                     attrs={key: _attr_value(value) for key, value in item.attrs.items()})
        return out


def _attr_value(value: object) -> object:
    """An HDF5 attribute as a plain Python value."""
    if isinstance(value, bytes):
        return value.decode()
    if isinstance(value, np.generic):
        return value.item()
    return value.tolist() if isinstance(value, np.ndarray) else value
