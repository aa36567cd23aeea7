"""Hostile inputs of issue 11, built for real (no tests here), and a probe that reads one in a
fresh process and reports its error, time and peak memory growth.

Every builder writes small files that *declare* something large or foreign: external storage
over a secret file, links and virtual datasets into another file, a fill-value dataset of
20000², a gzip chunk that inflates to 1 GB, a PNG header of 13000², PCD and npy headers of
billions of values, model cards of thousands of channels. Run as a script, the probe takes a
JSON list of calls ``[module:function, args, kwargs]`` and prints one JSON line per call.
"""

from __future__ import annotations

import json
import struct
import subprocess
import sys
import time
import zlib
from pathlib import Path

import h5py
import numpy as np

REPO = Path(__file__).resolve().parents[2]
SECRET = b"TERREX-TEST-SECRET-7f3c91d2"


# --- HDF5 ------------------------------------------------------------------------------------

def secret_file(path: Path, size: int = 4096) -> Path:
    """A file holding nothing but the secret, repeated to ``size`` bytes."""
    path.write_bytes((SECRET * (size // len(SECRET) + 1))[:size])
    return path


def _map_group(handle: h5py.File, **attrs) -> h5py.Group:
    handle.attrs["format"] = "terrex-map"
    handle.attrs["version"] = 1
    group = handle.create_group("map")
    group.attrs.update({"resolution": 0.075, "origin_x": 0.0, "origin_y": 0.0, "frame": "map", **attrs})
    return group


def leak_h5(path: Path, secret: Path) -> Path:
    """Issue 11 §1: ``/map/elevation`` stored in an external file (``secret``)."""
    with h5py.File(path, "w") as handle:
        _map_group(handle).create_dataset("elevation", shape=(64, 64), dtype="u1", external=[(str(secret), 0, 4096)])
    return path


def secret_h5(path: Path) -> Path:
    """An innocent-looking map file whose layer holds the secret's bytes (the target of links)."""
    values = np.frombuffer((SECRET * 200)[:4096], dtype=np.uint8).reshape(64, 64).astype(np.float32)
    with h5py.File(path, "w") as handle:
        _map_group(handle).create_dataset("elevation", data=values)
        handle.create_dataset("secret", data=values)
    return path


def external_link_h5(path: Path, target: Path) -> Path:
    with h5py.File(path, "w") as handle:
        _map_group(handle)["elevation"] = h5py.ExternalLink(str(target), "/secret")
    return path


def external_group_h5(path: Path, target: Path) -> Path:
    """``/map`` itself an external link to another file's map."""
    with h5py.File(path, "w") as handle:
        handle.attrs.update(format="terrex-map", version=1)
        handle["map"] = h5py.ExternalLink(str(target), "/map")
    return path


def soft_link_h5(path: Path) -> Path:
    with h5py.File(path, "w") as handle:
        handle.create_dataset("hidden", data=np.ones((8, 8), np.float32))
        _map_group(handle)["elevation"] = h5py.SoftLink("/hidden")
    return path


def virtual_h5(path: Path, source: Path) -> Path:
    layout = h5py.VirtualLayout(shape=(64, 64), dtype=np.float32)
    layout[:] = h5py.VirtualSource(str(source), "secret", shape=(64, 64))
    with h5py.File(path, "w") as handle:
        _map_group(handle).create_virtual_dataset("elevation", layout, fillvalue=0)
    return path


def fill_value_h5(path: Path, side: int = 20000) -> Path:
    """Issue 11 §2: a ``side``² float32 gzip dataset never written (a few KB on disk)."""
    with h5py.File(path, "w") as handle:
        _map_group(handle).create_dataset("elevation", shape=(side, side), dtype="f4", chunks=(256, 256),
                                          compression="gzip", fillvalue=1.0)
    return path


def zeros_deflate(megabytes: int) -> bytes:
    """A zlib stream of ``megabytes`` MiB of zeros, about 1 KB per MiB (built without them)."""
    block = bytes(1 << 20)
    compressor = zlib.compressobj(9, zlib.DEFLATED, -15)
    head = compressor.compress(block) + compressor.flush(zlib.Z_FULL_FLUSH)
    middle = compressor.compress(block) + compressor.flush(zlib.Z_FULL_FLUSH)
    end = compressor.flush()
    adler = ((megabytes << 20) % 65521) << 16 | 1  # adler32 of n zeros: a = 1, b = n mod 65521
    return b"\x78\xda" + head + middle * (megabytes - 1) + end + adler.to_bytes(4, "big")


def gzip_bomb_h5(path: Path, megabytes: int = 1024) -> Path:
    """A 64 × 64 uint8 layer in one gzip chunk that inflates to ``megabytes`` MiB (HDF5's
    deflate filter grows its buffer until the stream ends)."""
    with h5py.File(path, "w") as handle:
        layer = _map_group(handle).create_dataset("elevation", shape=(64, 64), dtype="u1", chunks=(64, 64),
                                                  compression="gzip")
        layer.id.write_direct_chunk((0, 0), zeros_deflate(megabytes))
    return path


def huge_chunk_h5(path: Path) -> Path:
    """A 10 × 10 layer declaring 5000 × 5000 chunks (resizable datasets may)."""
    with h5py.File(path, "w") as handle:
        _map_group(handle).create_dataset("elevation", shape=(10, 10), maxshape=(None, None), chunks=(5000, 5000),
                                          dtype="f4", compression="gzip")
    return path


def plain_map_h5(path: Path, values: np.ndarray | None = None, dtype: str = "f4", **attrs) -> Path:
    """A map file written by h5py directly (so that attributes and values may be anything)."""
    values = np.zeros((8, 8)) if values is None else values
    with h5py.File(path, "w") as handle:
        _map_group(handle, **attrs).create_dataset("elevation", data=values, dtype=dtype)
    return path


def lzf_h5(path: Path) -> Path:
    with h5py.File(path, "w") as handle:
        _map_group(handle).create_dataset("elevation", data=np.zeros((8, 8), np.float32), compression="lzf")
    return path


def deep_groups_h5(path: Path, depth: int = 40) -> Path:
    with h5py.File(path, "w") as handle:
        _map_group(handle).create_dataset("elevation", data=np.zeros((8, 8), np.float32))
        handle.create_group("/".join(["g"] * depth))
    return path


def long_run_h5(path: Path, run_file: Path, poses: int = 10**9) -> Path:
    """A copy of run file ``run_file`` whose ``/trajectory/t`` declares ``poses`` values (fill value)."""
    path.write_bytes(run_file.read_bytes())
    with h5py.File(path, "a") as handle:
        del handle["trajectory/t"]
        handle["trajectory"].create_dataset("t", shape=(poses,), dtype="f8", chunks=(1 << 16,), compression="gzip")
    return path


def external_run_h5(path: Path, run_file: Path, secret: Path) -> Path:
    """A copy of run file ``run_file`` whose ``/trajectory/x`` lives in ``secret``."""
    path.write_bytes(run_file.read_bytes())
    with h5py.File(path, "a") as handle:
        n = handle["trajectory/t"].shape[0]
        del handle["trajectory/x"]
        handle["trajectory"].create_dataset("x", shape=(n,), dtype="f8", external=[(str(secret), 0, 8 * n)])
    return path


def read_with_h5py(path: str, name: str = "map/elevation") -> None:
    """Read dataset ``name`` with h5py alone, bypassing Terrex's checks (shows a bomb is one)."""
    with h5py.File(path, "r") as handle:
        handle[name][()]


# --- images, point clouds, arrays, JSON --------------------------------------------------------

def png_chunk(kind: bytes, data: bytes) -> bytes:
    return struct.pack(">I", len(data)) + kind + data + struct.pack(">I", zlib.crc32(kind + data))


def png(path: Path, width: int, height: int, colour: int = 0, rows: int | None = None) -> Path:
    """An 8-bit PNG of zeros (``colour`` 0 grey, 2 RGB, 6 RGBA) whose image data hold ``rows`` of
    its ``height`` rows (all by default: a complete image), compressed row by row (the image is
    never in memory)."""
    samples = {0: 1, 2: 3, 6: 4}[colour]
    compressor = zlib.compressobj(9)
    row = bytes(width * samples + 1)  # filter byte 0, then the pixels
    data = b"".join(compressor.compress(row) for _ in range(height if rows is None else rows)) + compressor.flush()
    header = struct.pack(">IIBBBBB", width, height, 8, colour, 0, 0, 0)
    path.write_bytes(b"\x89PNG\r\n\x1a\n" + png_chunk(b"IHDR", header) + png_chunk(b"IDAT", data)
                     + png_chunk(b"IEND", b""))
    return path


def grey_png(path: Path, width: int, height: int) -> Path:
    """A complete 8-bit grey PNG of zeros."""
    return png(path, width, height)


def _pcd_header(points: int, data: str) -> str:
    return (f"VERSION 0.7\nFIELDS x y z\nSIZE 4 4 4\nTYPE F F F\nCOUNT 1 1 1\nWIDTH {points}\nHEIGHT 1\n"
            f"VIEWPOINT 0 0 0 1 0 0 0\nPOINTS {points}\nDATA {data}\n")


def two_point_pcd(path: Path) -> Path:
    """Two points 1 m apart: at 0.0001001 m cells (issue 11 §2) a 10⁸-cell grid."""
    path.write_text(_pcd_header(2, "ascii") + "0 0 0\n1 1 0\n")
    return path


def compressed_pcd(path: Path, points: int, expands_to: int) -> Path:
    """A ``binary_compressed`` PCD declaring ``points`` xyz points, whose LZF data expand to
    ``expands_to`` bytes (back references of 264 bytes, 3 bytes each)."""
    literal = bytes([0, 0])                       # one literal byte
    repeat = bytes([7 << 5, 255, 0])              # copy 264 bytes at distance 1
    lzf = literal + repeat * max((expands_to - 1) // 264, 0)
    body = struct.pack("<II", len(lzf), points * 12) + lzf
    path.write_bytes(_pcd_header(points, "binary_compressed").encode() + body)
    return path


def long_line_pcd(path: Path, megabytes: int = 64) -> Path:
    """An ascii PCD of one point whose only line is ``megabytes`` MiB of values."""
    path.write_bytes(_pcd_header(1, "ascii").encode() + b"0 " * (megabytes << 19) + b"\n")
    return path


def npy_header_only(path: Path, shape: tuple[int, ...], dtype: str = "<f8") -> Path:
    """A .npy file whose header declares ``shape`` but that holds no data."""
    with open(path, "wb") as handle:
        np.lib.format.write_array_header_1_0(handle, {"descr": dtype, "fortran_order": False, "shape": shape})
    return path


def gridmap_message(length: float, resolution: float = 0.01) -> dict:
    """A rosbridge grid_map message of ``length`` × ``length`` metres with a tiny data array."""
    return {"info": {"resolution": resolution, "length_x": length, "length_y": length,
                     "pose": {"position": {"x": 0.0, "y": 0.0, "z": 0.0}}},
            "layers": ["elevation"], "basic_layers": [],
            "data": [{"layout": {"dim": [{"label": "column_index", "size": 2}, {"label": "row_index", "size": 2}],
                                 "data_offset": 0}, "data": [0.0] * 4}],
            "outer_start_index": 0, "inner_start_index": 0}


def nested_json(depth: int) -> str:
    return "[" * depth + "]" * depth


# --- the probe -------------------------------------------------------------------------------

def _memory_kib(field: str) -> int:
    for line in Path("/proc/self/status").read_text().splitlines():
        if line.startswith(field + ":"):
            return int(line.split()[1])
    raise RuntimeError(f"no {field} in /proc/self/status")


def probe(calls: list[tuple[str, list, dict]], env: dict[str, str] | None = None) -> list[dict]:
    """Run each call (``"module:function"``, args, kwargs) in one fresh Python process, one
    after the other; per call: the exception's class and message (or None), the seconds it
    took and how far the process's peak RSS grew above the RSS before it (MB)."""
    import os

    # (here, not at the top: the probe runs this file as a script, where ``tests`` is no package
    # on the path of a fresh clone's install)
    from tests.testkit.timing import loaded_limit

    result = subprocess.run([sys.executable, str(Path(__file__).resolve()), json.dumps(calls)], cwd=REPO,
                            capture_output=True, text=True, timeout=loaded_limit(300), env={**os.environ, **(env or {})})
    if result.returncode != 0:
        raise RuntimeError(f"probe failed: {result.stderr[-3000:]}")
    return [json.loads(line) for line in result.stdout.splitlines()]


def _run_probe(calls: list) -> None:
    import importlib

    import costmodel.model.artifact  # (import torch & co. before measuring)
    import costmodel.io.importers  # noqa: F401 - imported for its side effect, as above

    for target, args, kwargs in calls:
        module, name = target.split(":")
        function = getattr(importlib.import_module(module), name)
        try:
            Path("/proc/self/clear_refs").write_text("5")  # reset the peak (VmHWM) to the current RSS
        except OSError:
            pass
        before = _memory_kib("VmRSS")
        started = time.perf_counter()
        error = message = None
        try:
            function(*args, **kwargs)
        except Exception as exc:  # noqa: BLE001 - reported, the test judges it
            error, message = f"{type(exc).__module__}.{type(exc).__qualname__}", str(exc)
        seconds = time.perf_counter() - started
        grown = (_memory_kib("VmHWM") - before) / 1024
        print(json.dumps({"call": target, "error": error, "message": message, "seconds": round(seconds, 4),
                          "rss_growth_mb": round(grown, 1)}), flush=True)


if __name__ == "__main__":
    _run_probe(json.loads(sys.argv[1]))
