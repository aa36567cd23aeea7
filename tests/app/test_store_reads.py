"""The store's cached reads (app/store/reads.py): a repeated read costs no query, and every
change — by this thread, another thread, or another process's store on the same folder (a
compute worker, a job) — is seen by the next read."""

from __future__ import annotations

import threading

import numpy as np
import pytest

from app.store import NotFound, Store
from costmodel import TerrainMap
from costmodel.io.profiles import profile_from_dict


def small_map(offset: float) -> TerrainMap:
    return TerrainMap({"elevation": np.arange(12, dtype=np.float32).reshape(3, 4) + offset}, 0.1)


def husky(window: str):
    return profile_from_dict("husky", {"window": window, "channels": ["elevation"], "cost_methods": ["slope"],
                                       "footprint": [0.99, 0.67]})


def test_a_repeated_read_is_kept_until_the_database_changes(tmp_path):
    store = Store(tmp_path / "data")
    record, _ = store.add_map(small_map(0), "json")
    first = store.get_map(record.id)
    assert store.get_map(record.id) is first            # kept: no query, no record built again
    store.add_map(small_map(1), "json")                  # any commit drops what was kept
    again = store.get_map(record.id)
    assert again == first and again is not first


def test_changes_by_another_process_or_thread_are_seen_at_once(tmp_path):
    store, other = Store(tmp_path / "data"), Store(tmp_path / "data")  # other: another process's store
    record, _ = store.add_map(small_map(0), "json")
    assert store.get_map(record.id).id == record.id
    other.delete_map(record.id)
    with pytest.raises(NotFound):
        store.get_map(record.id)
    other.put_robot(husky("1.2m"))
    assert store.get_robot("husky").profile.window == 16
    other.put_robot(husky("1.05m"))
    assert store.get_robot("husky").profile.window == 14
    writer = threading.Thread(target=store.put_robot, args=(husky("1.2m"),))
    writer.start()
    writer.join()
    assert store.get_robot("husky").profile.window == 16
    store.put_robot(husky("1.05m"), "husky@3")           # this thread's own write
    assert store.get_robot("husky").default_model == "husky@3"
    assert store.find_costmap(record.id, "husky@3") is None


def test_a_process_that_opens_a_running_store_does_not_write_to_open_it(tmp_path):
    """A compute worker opens the service's store (``seed_robots=False``) while another writer
    may hold the database: it must open and read, where seeding the robots (a write) is busy."""
    import sqlite3

    from app.db import StoreBusy

    Store(tmp_path)  # the service's first open seeds the robots
    writer = sqlite3.connect(tmp_path / "terrex.db", isolation_level=None)
    writer.execute("BEGIN IMMEDIATE")  # holds the write lock
    try:
        with pytest.raises(StoreBusy):
            Store(tmp_path, busy_timeout_s=0.1)
        attached = Store(tmp_path, busy_timeout_s=0.1, seed_robots=False)
        assert "spot" in {robot.name for robot in attached.list_robots()}
    finally:
        writer.execute("ROLLBACK")
        writer.close()
