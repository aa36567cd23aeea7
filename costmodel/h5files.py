"""HDF5 map files and run files (SPEC §3, docs/formats.md), read and written with h5py.

Readers validate everything they return and name the missing or malformed field in a
:class:`FormatError`; writers go through a temporary file and an atomic rename so that a
crash never leaves half a file under the final name.
"""

from __future__ import annotations

import os
import tempfile
from collections.abc import Callable, Iterator, Mapping
from contextlib import contextmanager
from dataclasses import dataclass, field
from pathlib import Path

import h5py
import numpy as np

from costmodel.budget import check_map_cells, check_output_values
from costmodel.errors import FormatError, MapError
from costmodel.run import COST_METHODS, Run, Trajectory
from costmodel.terrain_map import ELEVATION, TerrainMap

FORMAT_VERSION = 1
MAP_FORMAT = "terrex-map"
RUN_FORMAT = "terrex-run"
TRAJECTORY_FIELDS = ("t", "x", "y", "z", "roll", "pitch", "yaw", "v_cmd")


# --- low level -------------------------------------------------------------------------------

@contextmanager
def _open_for_reading(path: str | os.PathLike) -> Iterator[h5py.File]:
    path = Path(path)
    if not path.exists():
        raise FormatError(f"{path}: no such file")
    if path.is_dir():
        raise FormatError(f"{path}: is a directory, expected an HDF5 file")
    try:
        handle = h5py.File(path, "r")
    except OSError:
        raise FormatError(f"{path}: not a readable HDF5 file (truncated, corrupt or another format)") from None
    with handle:
        yield handle


def write_atomically(path: str | os.PathLike, fill: Callable[[h5py.File], None]) -> Path:
    """Create HDF5 file ``path`` by calling ``fill`` on a temporary file, then renaming it."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", suffix=".tmp", dir=path.parent)
    os.close(fd)
    try:
        with h5py.File(tmp, "w") as handle:
            fill(handle)
        os.replace(tmp, path)
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise
    return path


def _attr_text(value: object) -> str:
    return value.decode() if isinstance(value, bytes) else str(value)


def _float_attr(group: h5py.Group, name: str, where: str) -> float:
    if name not in group.attrs:
        raise FormatError(f"{where}: attribute {group.name}@{name} is missing")
    try:
        return float(np.asarray(group.attrs[name]).reshape(()))
    except (TypeError, ValueError):
        raise FormatError(f"{where}: attribute {group.name}@{name} is not a number") from None


def _check_format(handle: h5py.File, expected: tuple[str, ...], where: str) -> str | None:
    """The root ``format`` attribute (None when absent); raise on a foreign or newer file."""
    if "format" not in handle.attrs:
        return None
    fmt = _attr_text(handle.attrs["format"])
    if fmt not in expected:
        raise FormatError(f"{where}: format is {fmt!r}, expected {' or '.join(map(repr, expected))}")
    version = handle.attrs.get("version")
    if version is None or int(np.asarray(version).reshape(())) != FORMAT_VERSION:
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


def read_map_group(group: h5py.Group, where: str) -> TerrainMap:
    """Read and validate a ``/map`` group."""
    layers: dict[str, np.ndarray] = {}
    for name, item in group.items():
        if not isinstance(item, h5py.Dataset):
            raise FormatError(f"{where}: {item.name} is a group, expected a 2-D float layer")
        if item.ndim != 2 or not np.issubdtype(item.dtype, np.number):
            raise FormatError(f"{where}: layer {item.name} must be a 2-D numeric array, got {item.dtype} {item.shape}")
        layers[name] = item[()]
    if not layers:
        raise FormatError(f"{where}: {group.name} holds no layers")
    frame = _attr_text(group.attrs.get("frame", "map"))
    try:
        terrain = TerrainMap(layers, _float_attr(group, "resolution", where),
                             _float_attr(group, "origin_x", where), _float_attr(group, "origin_y", where), frame)
    except MapError as exc:
        raise FormatError(f"{where}: {exc}") from None
    if all(np.isnan(values).all() for values in terrain.layers.values()):
        raise FormatError(f"{where}: every cell of every layer is unknown (NaN)")
    return terrain


def write_map(path: str | os.PathLike, terrain: TerrainMap) -> Path:
    """Write a map file (root attrs ``format="terrex-map"``, ``version=1``, one ``/map`` group)."""
    def fill(handle: h5py.File) -> None:
        handle.attrs["format"] = MAP_FORMAT
        handle.attrs["version"] = FORMAT_VERSION
        write_map_group(handle.create_group("map", track_order=True), terrain)
    return write_atomically(path, fill)


def read_map(path: str | os.PathLike) -> TerrainMap:
    """Read the map of a map file, of a run file, or of any HDF5 file holding only a ``/map`` group."""
    where = str(path)
    with _open_for_reading(path) as handle:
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
    return write_atomically(path, fill)


def _vector(group: h5py.Group, name: str, where: str, n: int | None) -> np.ndarray:
    item = group.get(name)
    if item is None:
        raise FormatError(f"{where}: {group.name}/{name} is missing")
    if not isinstance(item, h5py.Dataset) or item.ndim != 1 or not np.issubdtype(item.dtype, np.number):
        raise FormatError(f"{where}: {group.name}/{name} must be a 1-D numeric array")
    values = item[()].astype(np.float64)
    if n is not None and values.shape[0] != n:
        raise FormatError(f"{where}: {group.name}/{name} has {values.shape[0]} values, /trajectory/t has {n}")
    return values


def read_run(path: str | os.PathLike) -> Run:
    """Read and validate a run file; errors name the missing or malformed field."""
    where = str(path)
    with _open_for_reading(path) as handle:
        fmt = _check_format(handle, (RUN_FORMAT,), where)
        if fmt is None:
            raise FormatError(f"{where}: not a Terrex run file (root attribute 'format' is missing)")
        for name in ("robot", "area", "source"):
            if name not in handle.attrs:
                raise FormatError(f"{where}: root attribute {name!r} is missing")
        map_group = handle.get("map")
        if not isinstance(map_group, h5py.Group):
            raise FormatError(f"{where}: /map is missing")
        terrain = read_map_group(map_group, where)
        if ELEVATION not in terrain.layers:
            raise FormatError(f"{where}: /map/{ELEVATION} is missing")
        traj = handle.get("trajectory")
        if not isinstance(traj, h5py.Group):
            raise FormatError(f"{where}: /trajectory is missing")
        t = _vector(traj, "t", where, None)
        n = t.shape[0]
        if n == 0:
            raise FormatError(f"{where}: /trajectory/t is empty")
        if not np.all(np.diff(t) > 0):
            raise FormatError(f"{where}: /trajectory/t must be strictly increasing")
        fields = {name: _vector(traj, name, where, n) for name in TRAJECTORY_FIELDS[1:]}
        feet = None
        if "feet" in traj:
            feet = traj["feet"][()].astype(np.float64)
            if feet.ndim != 3 or feet.shape[0] != n or feet.shape[2] != 3:
                raise FormatError(f"{where}: /trajectory/feet must be [N, F, 3] with N = {n}, got {feet.shape}")
        costs_group = handle.get("costs")
        if not isinstance(costs_group, h5py.Group) or not len(costs_group):
            raise FormatError(f"{where}: /costs holds no cost method")
        costs: dict[str, np.ndarray] = {}
        c_max = None
        for method in costs_group:
            if method not in COST_METHODS:
                raise FormatError(f"{where}: /costs/{method} is not a known cost method ({', '.join(COST_METHODS)})")
            costs[method] = _vector(costs_group, method, where, n)
            c_max = _float_attr(costs_group[method], "c_max", where)
        return Run(
            robot=_attr_text(handle.attrs["robot"]),
            area=_attr_text(handle.attrs["area"]),
            source=_attr_text(handle.attrs["source"]),
            map=terrain,
            trajectory=Trajectory(t=t, feet=feet, **fields),
            costs=costs,
            c_max=float(c_max),
        )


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
    with _open_for_reading(path) as handle:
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
            out[method] = TruthLayer(values=item[()].astype(np.float32),
                                     attrs={key: _attr_value(value) for key, value in item.attrs.items()})
        return out


def _attr_value(value: object) -> object:
    """An HDF5 attribute as a plain Python value."""
    if isinstance(value, bytes):
        return value.decode()
    if isinstance(value, np.generic):
        return value.item()
    return value.tolist() if isinstance(value, np.ndarray) else value
