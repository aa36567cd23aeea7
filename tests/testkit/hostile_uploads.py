"""Hostile and unlucky uploads of issue 26 other than bags, built for real (no tests here; the PNGs
that declare more than they hold, or hold a lot in few bytes, are ``hostile_files.png``): a 2 × 2 map stored in 4096²
chunks, and run files whose contents break the finite rules, declare millions of poses in a
few hundred KB, or carry a name of 20 MB.

Run files are written valid (``write_run``) and then changed with h5py, as an attacker's tool
would: ``Run`` itself refuses to hold such values.
"""

from __future__ import annotations

from pathlib import Path

import h5py
import numpy as np

from costmodel import Run, TerrainMap, Trajectory, write_run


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
