"""No orphans after a kill: a real ``terrex serve`` is SIGKILLed three times during a storm of
writes (maps as JSON and as files, datasets, costmaps); after each restart the store holds no
file that no row refers to, no temporary file, and every row's file — the docs' promise of
"nothing, or a complete file and its row" holds after any kill. Orphans planted while it was
down are removed by the start."""

from __future__ import annotations

import random
import shutil
import sqlite3
import threading
import time
from pathlib import Path

import httpx
import numpy as np
import pytest

from tests.testkit import hostile_files as hf
from tests.testkit import hostile_uploads as hu
from tests.testkit.measured import Server, store_orphans
from tests.testkit.readiness import start_state
from tests.testkit.timing import loaded_limit
from tests.testkit.waiting import wait_until

KILLS = 3
WRITERS = 6


def rows_without_files(data_dir: Path) -> list[str]:
    missing = []
    with sqlite3.connect(f"file:{data_dir / 'terrex.db'}?mode=ro", uri=True) as db:
        for folder, table in (("maps", "maps"), ("datasets", "datasets")):
            missing += [f"{folder}/{row[0]}" for row in db.execute(f"SELECT id FROM {table}")
                        if not (data_dir / folder / row[0][:2] / f"{row[0]}.h5").is_file()]
        missing += [f"costmaps/{row[0]}" for row in db.execute("SELECT id FROM costmaps")
                    if not (data_dir / "costmaps" / row[0][:2] / f"{row[0]}.npy").is_file()]
    return missing


def storm(server: Server, files: dict[str, bytes], stop: threading.Event, seed: int, stored: list[int]) -> None:
    """One writer: maps, datasets and costmaps, as fast as the server takes them, until ``stop``
    (or the server is gone); each write the server answered 200 or 201 appends its status to
    ``stored``."""
    rng = random.Random(seed)
    with httpx.Client(base_url=server.base, timeout=loaded_limit(30)) as client:
        while not stop.is_set():
            values = np.random.default_rng(rng.randrange(1 << 30)).random((24, 24)).round(3).tolist()
            try:
                kind = rng.randrange(4)
                if kind == 0:
                    answer = client.post("/v1/maps", json={"resolution": 0.075, "layers": {"elevation": values}})
                elif kind == 1:
                    answer = client.post("/v1/maps", files={"file": ("m.png", files["png"])},
                                         data={"resolution": "0.05"})
                elif kind == 2:
                    answer = client.post("/v1/datasets", files=[("file", ("r.h5", files[f"run{rng.randrange(4)}"]))])
                else:
                    answer = client.post("/v1/maps", json={"resolution": 0.075, "layers": {"elevation": values}})
                    if answer.status_code in (200, 201):
                        answer = client.post("/v1/costmaps", json={"map_id": answer.json()["id"], "robot": "spot",
                                                                   "model": "builtin:geometric"})
                if answer.status_code in (200, 201):
                    stored.append(answer.status_code)
            except httpx.HTTPError:  # the kill
                return


@pytest.fixture(scope="module")
def files(tmp_path_factory) -> dict[str, bytes]:
    d = tmp_path_factory.mktemp("storm")
    found = {f"run{k}": hu.run_file(d / f"run{k}.h5", n=200, seed=k).read_bytes() for k in range(4)}
    found["png"] = hf.png(d / "m.png", 300, 300).read_bytes()
    return found


def test_no_orphans_after_kills_during_a_write_storm(tmp_path, files):
    data = tmp_path / "data"
    rng = random.Random(26)
    server = Server(data, warm_up=False).start()  # (nothing here plans: no planner kernels to load)
    try:
        for kill in range(KILLS):
            stop, stored = threading.Event(), []
            writers = [threading.Thread(target=storm, args=(server, files, stop, 100 * kill + k, stored))
                       for k in range(WRITERS)]
            for writer in writers:
                writer.start()
            # the storm under way (a loaded machine's fresh server can take longer than the moment
            # below to store its first write: a kill then found nothing in flight, nothing stored)
            # (and a map among what is stored: the last round plants a copy of one)
            wait_until(lambda stored=stored: stored and next((data / "maps").rglob("*.h5"), None), loaded_limit(60),
                       "the storm's first stored write and map",
                       describe=lambda server=server: start_state(server))
            time.sleep(rng.uniform(1.5, 4.0))  # (a random moment in the storm is the point: not a wait for a state)
            server.kill()
            stop.set()
            for writer in writers:
                writer.join(60)
            if kill == KILLS - 1:  # plant what a crash could leave, beside what this one left
                some = next((data / "maps").rglob("*.h5"))
                fake = "ab" + "0" * 62
                (data / "maps" / "ab").mkdir(exist_ok=True)
                shutil.copy(some, data / "maps" / "ab" / f"{fake}.h5")
                (some.parent / f".{some.name}.half.tmp").write_bytes(b"half")
                (data / "tmp" / "upload.h5").write_bytes(b"in flight")
                (data / "models" / ("cd" * 32)).mkdir(parents=True, exist_ok=True)
            server = Server(data, warm_up=False).start()
            assert store_orphans(data) == [], f"after kill {kill + 1}"
            assert rows_without_files(data) == [], f"after kill {kill + 1}"
        with server.client() as client:
            assert client.get("/v1/maps").status_code == 200
            again = client.post("/v1/maps", json={"resolution": 0.1, "layers": {"elevation": [[0.0, 1.0]]}})
            assert again.status_code in (200, 201), again.text
        assert "removed files no row refers to" in server.log.read_text()
    finally:
        server.stop()
