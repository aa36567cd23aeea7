"""Hostile and unlucky uploads of issue 26 other than bags, built for real (no tests here): PNGs
that declare more than they hold (or hold a lot in few bytes), a 2 × 2 map stored in 4096²
chunks, and run files whose contents break the finite rules, declare millions of poses in a
few hundred KB, or carry a name of 20 MB.

Run files are written valid (``write_run``) and then changed with h5py, as an attacker's tool
would: ``Run`` itself refuses to hold such values.
"""

from __future__ import annotations

import struct
import zlib
from pathlib import Path

import h5py
import numpy as np

from costmodel import Run, TerrainMap, Trajectory, write_run


def png_chunk(kind: bytes, data: bytes) -> bytes:
    return struct.pack(">I", len(data)) + kind + data + struct.pack(">I", zlib.crc32(kind + data))


def png(path: Path, width: int, height: int, colour: int = 0, rows: int | None = None) -> Path:
    """An 8-bit PNG of zeros (``colour`` 0 grey, 6 RGBA) whose image data hold ``rows`` of its
    ``height`` rows (all by default: a complete image), compressed row by row."""
    samples = {0: 1, 2: 3, 6: 4}[colour]
    compressor = zlib.compressobj(9)
    row = bytes(width * samples + 1)
    data = b"".join(compressor.compress(row) for _ in range(height if rows is None else rows)) + compressor.flush()
    header = struct.pack(">IIBBBBB", width, height, 8, colour, 0, 0, 0)
    path.write_bytes(b"\x89PNG\r\n\x1a\n" + png_chunk(b"IHDR", header) + png_chunk(b"IDAT", data)
                     + png_chunk(b"IEND", b""))
    return path


def chunked_map_h5(path: Path, shape=(2, 2), chunks=(4096, 4096)) -> Path:
    """A map file whose small elevation layer is stored in huge (resizable) chunks."""
    with h5py.File(path, "w") as handle:
        handle.attrs.update(format="terrex-map", version=1)
        group = handle.create_group("map")
        group.attrs.update(resolution=0.1, origin_x=0.0, origin_y=0.0, frame="map")
        layer = group.create_dataset("elevation", shape=shape, maxshape=(None, None), chunks=chunks, dtype="f4",
                                     compression="gzip")
        layer[...] = 1.0
    return path


def run(n: int = 40, robot: str = "spot", seed: int = 0) -> Run:
    """A valid spot run of ``n`` poses across a 40 x 40 map."""
    rng = np.random.default_rng(seed)
    terrain = TerrainMap({"elevation": rng.normal(0, 0.02, (40, 40)).astype(np.float32)}, 0.075)
    t = np.arange(n) * 0.1
    x = 0.5 + 0.05 * t * 10 / n * 40 * 0.075
    zeros = np.zeros(n)
    trajectory = Trajectory(t=t, x=x, y=zeros + 1.5, z=zeros, roll=zeros, pitch=zeros, yaw=zeros,
                            v_cmd=np.full(n, 0.3), feet=np.zeros((n, 4, 3)))
    return Run(robot, "hall", f"test:{seed}", terrain, trajectory, {"angle": 1.0 + rng.random(n)}, 10.0)


def run_file(path: Path, n: int = 40, seed: int = 0) -> Path:
    return write_run(path, run(n, seed=seed))


def changed_run(path: Path, dataset: str, index: int, value: float, seed: int = 0) -> Path:
    """A valid run file whose ``dataset`` (``trajectory/t``, ``costs/angle``, ...) holds
    ``value`` at ``index``."""
    run_file(path, seed=seed)
    with h5py.File(path, "a") as handle:
        values = handle[dataset][()]
        values[index] = value
        handle[dataset][...] = values
    return path


def long_attribute_run(path: Path, name: str, length: int) -> Path:
    """A valid run file whose root attribute ``name`` (robot, area, source) is ``length`` characters."""
    run_file(path)
    with h5py.File(path, "a") as handle:
        handle.attrs[name] = "r" * length
    return path


def many_poses_run(path: Path, poses: int) -> Path:
    """A run file whose trajectory and costs declare ``poses`` values, never written (their fill
    value: a few KB; issue 26's had 7.4 M poses in 960 KB and cost the server 396 MB)."""
    run_file(path)
    with h5py.File(path, "a") as handle:
        fields = ("t", "x", "y", "z", "roll", "pitch", "yaw", "v_cmd")
        for group, names in (("trajectory", fields), ("costs", ("angle",))):
            for name in names:
                del handle[group][name]
                dataset = handle[group].create_dataset(name, shape=(poses,), dtype="f8", chunks=(1 << 16,),
                                                       compression="gzip")
                if group == "costs":
                    dataset.attrs["c_max"] = 10.0
        del handle["trajectory/feet"]
    return path
