"""Point clouds: PCD v0.7 files (ascii, binary, binary_compressed) and ``[N, 3|6]`` arrays.

A cloud becomes a map by :func:`pointcloud_to_map`: the maximal elevation per cell of a
world-aligned grid, and Lab ``a``, ``b`` layers (the colour of each cell's highest point)
when the points carry colour. Points are taken as stored: the PCD ``VIEWPOINT`` is not
applied (as PCL's readers do), so the cloud must already be in a frame with z up.
"""

from __future__ import annotations

import io
import os
import warnings
from pathlib import Path

import numpy as np

from costmodel.core.budget import check_input_values
from costmodel.core.errors import FormatError, MapError
from costmodel.io.importers.binning import bin_max
from costmodel.io.importers.colour import lab_ab, unpack_rgb
from costmodel.core.terrain_map import TerrainMap

_PCD_TYPES = {"F": "f", "I": "i", "U": "u"}
_HEADER_KEYS = ("VERSION", "FIELDS", "SIZE", "TYPE", "COUNT", "WIDTH", "HEIGHT", "VIEWPOINT", "POINTS", "DATA")
# an ascii line holds one point: at most this many bytes per value (``repr`` of a float64 is
# at most 24), so a hostile single line cannot make the text parser buffer the whole file
_ASCII_BYTES_PER_VALUE = 64
_SCAN_BLOCK = 1 << 22


def pointcloud_to_map(points: np.ndarray, resolution: float, *, origin: tuple[float, float] | None = None,
                      shape: tuple[int, int] | None = None, frame: str = "map",
                      rgb_scale: float | None = None) -> TerrainMap:
    """Bin ``points`` (``[N, 3]`` x y z, or ``[N, 6]`` x y z r g b; metres) to a map.

    ``elevation`` is the maximal z per cell of ``resolution`` metres; the grid is
    world-aligned (see :func:`costmodel.io.importers.binning.bin_max` for ``origin`` and
    ``shape``). With colour, ``a`` and ``b`` are the Lab channels of the colour of the
    highest point in each cell (not a mean: the top surface is what the camera sees and what
    the elevation describes). RGB is in 0-255 or 0-1: ``rgb_scale`` says which (255 or 1);
    left None, values above 1 anywhere mean 0-255. Points with a non-finite coordinate are
    dropped.
    """
    points = np.asarray(points)
    if points.ndim != 2 or points.shape[1] not in (3, 6) or not np.issubdtype(points.dtype, np.number):
        raise MapError(f"a point cloud must be a numeric [N, 3] (x y z) or [N, 6] (x y z r g b) array, "
                       f"got {points.dtype} {points.shape}")
    if points.shape[0] == 0:
        raise MapError("the point cloud holds no points")
    points = points.astype(np.float64, copy=False)
    values = None
    if points.shape[1] == 6:
        colour = points[:, 3:]
        if not (np.isfinite(colour).all() and colour.min() >= 0 and colour.max() <= 255):
            raise MapError("point colours (r g b) must be numbers in 0-255 or 0-1")
        values = {channel: colour[:, k] for k, channel in enumerate("rgb")}
    terrain = bin_max(points[:, 0], points[:, 1], points[:, 2], resolution, origin=origin, shape=shape,
                      values=values, frame=frame)
    if values is None:
        return terrain
    rgb = np.stack([terrain.layers.pop(channel) for channel in "rgb"], axis=-1).astype(np.float64)
    if rgb_scale is None:
        rgb_scale = 255.0 if colour.max() > 1.0 else 1.0
    a, b = lab_ab(rgb / rgb_scale)
    terrain.layers["a"] = a.astype(np.float32)
    terrain.layers["b"] = b.astype(np.float32)
    return terrain


# --- PCD -------------------------------------------------------------------------------------

def read_pcd(path: str | os.PathLike) -> np.ndarray:
    """The points of a PCD v0.7 file as float64 ``[N, 3]`` (x y z) or ``[N, 6]`` (x y z r g b, 0-255).

    Reads ``DATA ascii`` (one point per line), ``binary`` and ``binary_compressed`` (LZF);
    colour from a packed ``rgb``/``rgba`` field or from separate ``r g b`` fields; other
    fields (normals, intensity, padding ``_``) are skipped. Points are not filtered here (NaN
    stays). The declared points × values per point are checked against the input budget
    (``costmodel.core.budget.check_input_values``) before any data is parsed or decompressed.
    """
    path = Path(path)
    raw = path.read_bytes()
    where = str(path)
    header, body = _split_header(raw, where)
    fields = header["FIELDS"]
    n = len(fields)
    sizes = _ints(header, "SIZE", n, where)
    types = header.get("TYPE", [])
    counts = _ints(header, "COUNT", n, where) if "COUNT" in header else [1] * n
    if len(types) != n or any(t not in _PCD_TYPES for t in types):
        raise FormatError(f"{where}: TYPE must give one of F, I, U for each of the {n} fields")
    for name, size, kind in zip(fields, sizes, types):
        if size not in (1, 2, 4, 8) or (kind == "F" and size not in (4, 8)):
            raise FormatError(f"{where}: field {name!r} has unsupported SIZE {size} for TYPE {kind}")
    if any(count < 1 for count in counts):
        raise FormatError(f"{where}: COUNT must be at least 1 for each field")
    n_points = _points(header, where)
    check_input_values(float(n_points) * sum(counts), f"{where}: {n_points} points of {sum(counts)} values")
    dtype = _dtype(fields, sizes, types, counts)
    mode = header["DATA"][0].lower() if header.get("DATA") else ""
    if mode == "ascii":
        table = _read_ascii(body, n_points, dtype, where)
    elif mode == "binary":
        if len(body) < n_points * dtype.itemsize:
            raise FormatError(f"{where}: truncated: {n_points} points need {n_points * dtype.itemsize} "
                              f"bytes of data, the file has {len(body)}")
        table = np.frombuffer(body, dtype=dtype, count=n_points)
    elif mode == "binary_compressed":
        table = _read_compressed(body, n_points, dtype, where)
    else:
        raise FormatError(f"{where}: DATA must be ascii, binary or binary_compressed, got {mode!r}")
    return _points_array(table, where)


def _split_header(raw: bytes, where: str) -> tuple[dict[str, list[str]], bytes]:
    header: dict[str, list[str]] = {}
    position = 0
    while position < len(raw):
        end = raw.find(b"\n", position)
        end = len(raw) if end < 0 else end
        line = raw[position:end].decode("ascii", errors="replace").strip()
        position = end + 1
        if not line or line.startswith("#"):
            continue
        key, *rest = line.split()
        key = key.upper()
        if key not in _HEADER_KEYS:
            raise FormatError(f"{where}: not a PCD file (unexpected header line {line[:40]!r})")
        header[key] = rest
        if key == "DATA":
            break
    for key in ("FIELDS", "SIZE", "TYPE", "DATA"):
        if key not in header:
            raise FormatError(f"{where}: not a PCD file (header line {key} is missing)")
    return header, raw[position:]


def _ints(header: dict[str, list[str]], key: str, n: int, where: str) -> list[int]:
    try:
        values = [int(v) for v in header.get(key, [])]
    except ValueError:
        raise FormatError(f"{where}: {key} must be integers") from None
    if len(values) != n:
        raise FormatError(f"{where}: {key} gives {len(values)} values for {n} fields")
    return values


def _points(header: dict[str, list[str]], where: str) -> int:
    try:
        if "POINTS" in header:
            n_points = int(header["POINTS"][0])
        else:
            n_points = int(header["WIDTH"][0]) * int(header.get("HEIGHT", ["1"])[0])
    except (KeyError, IndexError, ValueError):
        raise FormatError(f"{where}: POINTS (or WIDTH and HEIGHT) must give the number of points") from None
    if n_points < 0:
        raise FormatError(f"{where}: the number of points must not be negative, got {n_points}")
    return n_points


def _dtype(fields: list[str], sizes: list[int], types: list[str], counts: list[int]) -> np.dtype:
    names: list[str] = []
    formats: list[object] = []
    for index, (name, size, kind, count) in enumerate(zip(fields, sizes, types, counts)):
        unique = name if name != "_" and name not in names else f"_pad{index}"
        base = np.dtype(f"<{_PCD_TYPES[kind]}{size}")
        names.append(unique)
        formats.append(base if count == 1 else (base, (count,)))
    return np.dtype({"names": names, "formats": formats})


def _read_ascii(body: bytes, n_points: int, dtype: np.dtype, where: str) -> np.ndarray:
    columns = sum(int(np.prod(dtype[name].shape, dtype=int)) for name in dtype.names)
    longest = _ASCII_BYTES_PER_VALUE * columns
    if _longest_line(body) > longest:
        raise FormatError(f"{where}: an ascii line is longer than {longest} bytes ({columns} values per point, "
                          f"one point per line)")
    try:
        with warnings.catch_warnings():  # blank lines and empty data: counted below
            warnings.simplefilter("ignore", UserWarning)
            values = (np.loadtxt(io.BytesIO(body), dtype=np.float64, max_rows=n_points, ndmin=2, comments=None)
                      if n_points else np.zeros((0, columns)))
    except ValueError:
        raise FormatError(f"{where}: ascii data holds a value that is not a number, or a line without "
                          f"{columns} values") from None
    if values.shape[0] < n_points:
        raise FormatError(f"{where}: truncated: {n_points} points need {n_points} ascii lines, "
                          f"the file has {values.shape[0]}")
    if n_points and values.shape[1] != columns:
        raise FormatError(f"{where}: ascii lines hold {values.shape[1]} values, the header declares {columns}")
    values = values.reshape(n_points, columns)
    table = np.zeros(n_points, dtype=dtype)
    column = 0
    for name in dtype.names:
        width = int(np.prod(dtype[name].shape, dtype=int))
        chunk = values[:, column:column + width].reshape((n_points,) + dtype[name].shape)
        table[name] = chunk.astype(dtype[name].base)
        column += width
    return table


def _longest_line(body: bytes) -> int:
    """The length in bytes of the longest line of ``body`` (scanned in blocks: bounded memory)."""
    longest, line_start = 0, 0
    data = np.frombuffer(body, dtype=np.uint8)
    for block in range(0, data.size, _SCAN_BLOCK):
        ends = np.flatnonzero(data[block:block + _SCAN_BLOCK] == 10) + block
        if ends.size:
            longest = max(longest, int(ends[0]) - line_start, int(np.diff(ends).max(initial=0)) - 1)
            line_start = int(ends[-1]) + 1
    return max(longest, data.size - line_start)


def _read_compressed(body: bytes, n_points: int, dtype: np.dtype, where: str) -> np.ndarray:
    if len(body) < 8:
        raise FormatError(f"{where}: truncated binary_compressed data")
    compressed_size, raw_size = np.frombuffer(body[:8], dtype="<u4")
    if len(body) < 8 + compressed_size:
        raise FormatError(f"{where}: truncated: {compressed_size} compressed bytes announced, "
                          f"{len(body) - 8} present")
    if raw_size != n_points * dtype.itemsize:
        raise FormatError(f"{where}: binary_compressed holds {raw_size} bytes, {n_points} points need "
                          f"{n_points * dtype.itemsize}")
    try:
        data = lzf_decompress(body[8:8 + compressed_size], int(raw_size))
    except ValueError as exc:
        raise FormatError(f"{where}: corrupt binary_compressed data ({exc})") from None
    # binary_compressed stores the fields one after the other (all x, then all y, ...).
    table = np.zeros(n_points, dtype=dtype)
    offset = 0
    for name in dtype.names:
        length = n_points * dtype[name].itemsize
        column = np.frombuffer(data, dtype=dtype[name].base, count=length // dtype[name].base.itemsize,
                               offset=offset)
        table[name] = column.reshape((n_points,) + dtype[name].shape)
        offset += length
    return table


def lzf_decompress(data: bytes, size: int) -> bytes:
    """Decompress an LZF block (liblzf format, as PCL writes it) of known output ``size``;
    stops (ValueError) as soon as the output would exceed ``size``."""
    out = bytearray()
    position = 0
    end = len(data)
    while position < end:
        if len(out) > size:
            raise ValueError(f"the data decompress to more than the declared {size} bytes")
        control = data[position]
        position += 1
        if control < 32:  # a literal run of control + 1 bytes
            length = control + 1
            if position + length > end:
                raise ValueError("literal run past the end of the input")
            out += data[position:position + length]
            position += length
            continue
        length = control >> 5
        if length == 7:
            if position >= end:
                raise ValueError("back reference past the end of the input")
            length += data[position]
            position += 1
        if position >= end:
            raise ValueError("back reference past the end of the input")
        distance = ((control & 0x1F) << 8) + data[position] + 1
        position += 1
        length += 2
        start = len(out) - distance
        if start < 0:
            raise ValueError("back reference before the start of the output")
        if distance >= length:
            out += out[start:start + length]
        else:  # overlapping copy: the output repeats with period ``distance``
            pattern = bytes(out[start:])
            out += (pattern * (length // distance + 1))[:length]
    if len(out) != size:
        raise ValueError(f"decompressed {len(out)} bytes, expected {size}")
    return bytes(out)


def _points_array(table: np.ndarray, where: str) -> np.ndarray:
    names = table.dtype.names
    missing = [axis for axis in "xyz" if axis not in names]
    if missing:
        raise FormatError(f"{where}: PCD has no field {missing[0]!r} (fields: {' '.join(names)})")
    if table.shape[0] == 0:
        raise FormatError(f"{where}: the point cloud holds no points")
    xyz = [np.asarray(table[axis], dtype=np.float64).reshape(len(table), -1)[:, 0] for axis in "xyz"]
    if "rgb" in names or "rgba" in names:
        rgb = unpack_rgb(table["rgb" if "rgb" in names else "rgba"].reshape(len(table), -1)[:, 0]) * 255.0
        return np.column_stack(xyz + [rgb])
    if all(channel in names for channel in "rgb"):
        return np.column_stack(xyz + [np.asarray(table[c], dtype=np.float64).reshape(len(table), -1)[:, 0]
                                      for c in "rgb"])
    return np.column_stack(xyz)
