"""A full disk against a real ``terrex serve`` whose data folder is a 64 MB tmpfs: every write
that cannot complete answers 507 ``insufficient-storage`` with ``Retry-After`` (never a 500),
leaves nothing half-written (no file without its row, nothing left in ``tmp/``), the server
survives repeated failures (a multipart dataset upload after ENOSPC once crashed it in libhdf5),
reads go on, and once space is freed every write works again.

Where the test cannot mount a tmpfs (no root), a per-file size limit (``RLIMIT_FSIZE``, which
makes a write fail with EFBIG as a full disk fails with ENOSPC) stands in; where neither works
the test is skipped saying why.
"""

from __future__ import annotations

import json
import os
import resource
import shutil
import subprocess
from collections.abc import Callable, Iterator
from pathlib import Path

import numpy as np
import pytest

from tests.testkit import hostile_files as hf
from tests.testkit import hostile_uploads as hu
from tests.testkit.measured import Server, assert_in_time, measure, settle, store_orphans, watching
from tests.testkit.processes import descendants

MIB = 1 << 20
DISK_MB = 64
MIN_FREE = MIB  # TERREX_MIN_FREE_BYTES of the server under test
FSIZE_LIMIT = 256 * 1024
ROBOT = {"kind": "wheeled", "channels": ["elevation"], "cost_methods": ["slope"], "footprint": [0.5, 0.4]}


def small_map(seed: int, side: int = 32) -> dict:
    values = np.random.default_rng(seed).random((side, side)).round(3)
    return {"resolution": 0.075, "origin": [0.0, 0.0], "layers": {"elevation": values.tolist()}}


def tmpfs(folder: Path) -> bool:
    """Mount a tmpfs of :data:`DISK_MB` at ``folder``; whether that worked."""
    folder.mkdir(parents=True, exist_ok=True)
    try:
        done = subprocess.run(["mount", "-t", "tmpfs", "-o", f"size={DISK_MB}m", "tmpfs", str(folder)],
                              capture_output=True, timeout=30)
    except (OSError, subprocess.TimeoutExpired):
        return False
    return done.returncode == 0


@pytest.fixture(scope="module")
def disk(tmp_path_factory) -> Iterator[tuple[str, Path]]:
    """``("tmpfs", folder)`` on a small file system, else ``("fsize", folder)``."""
    folder = tmp_path_factory.mktemp("small-disk") / "mnt"
    if os.environ.get("TERREX_TEST_DISK") != "fsize" and tmpfs(folder):  # (fsize: try the fallback here)
        try:
            yield "tmpfs", folder
        finally:
            subprocess.run(["umount", "-l", str(folder)], capture_output=True, timeout=30)
        return
    if not hasattr(resource, "RLIMIT_FSIZE"):
        pytest.skip("no small file system: mounting a tmpfs failed (not root?) and RLIMIT_FSIZE is unavailable")
    folder.mkdir(parents=True, exist_ok=True)
    yield "fsize", folder


@pytest.fixture(scope="module")
def server(disk):
    kind, folder = disk
    limit = None if kind == "tmpfs" else lambda: resource.setrlimit(resource.RLIMIT_FSIZE,
                                                                       (FSIZE_LIMIT, resource.RLIM_INFINITY))
    server = Server(folder / "data", env={"TERREX_MIN_FREE_BYTES": str(MIN_FREE)}, preexec_fn=limit,
                    compute_workers=True)
    server.log = folder.parent / "server.log"  # (not on the disk it fills)
    server.start()
    settle(server)
    with watching(server):
        yield server
    server.stop()


def stored(server: Server) -> dict[str, set[str]]:
    """The files of each store folder (and tmp/), by name."""
    return {folder: {p.name for p in (server.data_dir / folder).rglob("*") if p.is_file()}
            for folder in ("maps", "datasets", "costmaps", "models", "tmp")}


def fill(folder: Path, keep: int) -> Path:
    """A file that takes all but ``keep`` bytes of ``folder``'s file system."""
    filler = folder / "filler"
    with open(filler, "ab") as out:
        while (free := shutil.disk_usage(folder).free) > keep:
            try:
                out.write(bytes(min(free - keep, 4 * MIB)))
                out.flush()
            except OSError:
                break
    return filler


def writes(tmp: Path, map_id: str) -> dict[str, Callable]:
    """Every kind of write the service does, by name."""
    run = hu.run_file(tmp / "run.h5", seed=7).read_bytes()
    big_run = hu.run_file(tmp / "big-run.h5", n=8000, seed=8).read_bytes()  # 1 MB
    png = hf.png(tmp / "big.png", 2048, 2048)  # 20 KB that make a map of 16 MB
    body = json.dumps(small_map(11)).encode()
    big_body = json.dumps(small_map(13, side=200)).encode()  # 300 KB
    return {
        "big map json": lambda c: c.post("/v1/maps", content=big_body, headers={"Content-Type": "application/json"}),
        "big dataset": lambda c: c.post("/v1/datasets", files=[("file", ("big.h5", big_run, "application/x-hdf5"))]),
        "map json": lambda c: c.post("/v1/maps", content=body, headers={"Content-Type": "application/json"}),
        "map multipart": lambda c: c.post("/v1/maps", files={"file": ("m.json", body, "application/json")}),
        "map png (the worker writes 16 MB)": lambda c: c.post("/v1/maps", files={"file": ("big.png", png.read_bytes())},
                                                               data={"resolution": "0.1"}),
        "dataset multipart": lambda c: c.post("/v1/datasets", files=[("file", ("run.h5", run, "application/x-hdf5"))]),
        "dataset raw": lambda c: c.post("/v1/datasets", content=run, headers={"Content-Type": "application/x-hdf5"}),
        "model": lambda c: c.post("/v1/models/m/versions",
                                  files={"weights": ("w", b"\0" * 4096), "card": ("c", b"{}")}),
        "costmap": lambda c: c.post("/v1/costmaps", json={"map_id": map_id, "robot": "spot",
                                                           "model": "builtin:geometric"}),
        "plan with an inline map": lambda c: c.post("/v1/plans", json={
            "map": small_map(12), "robot": "spot", "model": "builtin:geometric",
            "start": {"x": 0.3, "y": 0.3}, "goal": {"x": 2.0, "y": 2.0}}),
        "robot": lambda c: c.put("/v1/robots/husky", json=ROBOT),
    }


def assert_507_or_done(measured, name: str) -> None:
    response = measured.response
    assert response.status_code != 500 and response.status_code < 600, (name, response.text)
    if response.status_code == 507:
        problem = response.json()
        assert problem["type"] == "urn:terrex:problem:insufficient-storage", problem
        assert response.headers["content-type"].startswith("application/problem+json")
        assert int(response.headers["retry-after"]) >= 1, response.headers
    else:  # a write small enough to complete (a database row): it completed
        assert response.status_code in (200, 201, 202), (name, response.status_code, response.text)
    assert_in_time(measured)


def test_a_full_disk_is_a_507_and_writes_work_once_space_is_freed(server, disk, tmp_path):
    kind, folder = disk
    with server.client() as client:
        first = client.post("/v1/maps", json=small_map(1))
        assert first.status_code == 201, first.text
        # first uses load code (the profile checks import torch, issue 24; the geometric cost and
        # the planner compile): not in the measured part
        assert client.put("/v1/robots/warm", json=ROBOT).status_code == 201
        warm = {"map_id": first.json()["id"], "robot": "spot", "model": "builtin:geometric"}
        assert client.post("/v1/costmaps", json=warm).status_code == 201
        assert client.post("/v1/plans", json={**warm, "start": {"x": 0.3, "y": 0.3},
                                               "goal": {"x": 2.0, "y": 2.0}}).status_code == 200
    map_id = first.json()["id"]
    filler = fill(folder, 0) if kind == "tmpfs" else None
    operations = writes(tmp_path, map_id)
    for _ in range(3):  # repeated failures: the server keeps answering (it once crashed after three)
        for name, send in operations.items():
            measured = measure(server, send)
            if kind == "tmpfs" or name.startswith("big"):  # (fsize: only files past the limit fail)
                assert_507_or_done(measured, name)
                assert measured.response.status_code == 507 or not name.startswith("big"), measured.line()
            assert measured.response.status_code != 500, (name, measured.response.text)
    with server.client() as client:  # reads go on
        assert client.get(f"/v1/maps/{map_id}").status_code == 200
        assert client.get(f"/v1/maps/{map_id}/file").status_code == 200
        assert client.get("/v2/health/ready").status_code == 200
    assert store_orphans(server.data_dir) == []  # nothing half-written, no file without its row
    if filler is not None:
        filler.unlink()
    else:  # the limit is per process: the server's workers (and their forkserver) inherited it
        for pid in (server.process.pid, *descendants(server.process.pid)):
            try:
                resource.prlimit(pid, resource.RLIMIT_FSIZE, (resource.RLIM_INFINITY, resource.RLIM_INFINITY))
            except (ProcessLookupError, PermissionError):  # only a process that ended (a zombie) refuses
                assert not os.path.exists(f"/proc/{pid}/exe"), f"process {pid} keeps its file size limit"
    again = {name: measure(server, send).response for name, send in operations.items()}
    for name in ("big map json", "big dataset", "map json", "map multipart", "map png (the worker writes 16 MB)",
                 "dataset multipart", "costmap", "plan with an inline map", "robot"):
        assert again[name].status_code in (200, 201), (name, again[name].text)
    # (the write went through; the weights are not safetensors)
    assert again["model"].status_code == 422, again["model"].text


def test_a_body_that_fills_the_disk_while_it_streams_is_a_507(server, disk):
    kind, folder = disk
    if kind != "tmpfs":
        pytest.skip("needs a small file system to fill (no tmpfs could be mounted)")
    filler = fill(folder, 3 * MIB)
    try:
        def chunks():
            for _ in range(8):
                yield bytes(MIB)  # 8 MiB, no Content-Length: the room cannot be checked beforehand

        measured = measure(server, lambda c: c.post("/v1/datasets", content=chunks(),
                                                     headers={"Content-Type": "application/x-hdf5"}))
        assert_507_or_done(measured, "chunked dataset")
        assert measured.response.status_code == 507
        assert stored(server)["tmp"] == set()
    finally:
        filler.unlink()
