"""The embedded store: content-addressed maps and datasets, immutable model versions and
aliases, the costmap cache, robot profiles, and what survives a reopen."""

from __future__ import annotations

import hashlib
import pickle
import sqlite3
import time

import numpy as np
import pytest

from app.db import StoreBusy
from app.refs import ModelRef, parse_ref
from app.store import Conflict, NotFound, Store, map_digest
from costmodel import ROBOTS, TerrainMap, write_map
from costmodel.core.errors import FormatError, ModelError, TerrexError


@pytest.fixture()
def store(tmp_path):
    return Store(tmp_path / "data")


def small_map(offset: float = 0.0) -> TerrainMap:
    elevation = np.arange(12, dtype=np.float32).reshape(3, 4) + offset
    elevation[0, 0] = np.nan
    return TerrainMap({"elevation": elevation}, 0.1, 1.0, 2.0, "odom")


def test_maps_are_addressed_by_content(store, tmp_path):
    info, created = store.add_map(small_map(), "json")
    assert created and info.shape == [3, 4] and info.origin == [1.0, 2.0] and info.frame == "odom"
    assert info.layers["elevation"]["unknown_fraction"] == pytest.approx(1 / 12)
    again, created = store.add_map(small_map(), "json")
    assert not created and again.id == info.id
    other_nan = small_map()
    other_nan.layers["elevation"][0, 0] = np.float32(np.frombuffer(b"\x01\x00\xc0\x7f", "<f4")[0])  # another NaN
    assert map_digest(other_nan) == info.id
    assert store.add_map(small_map(1.0), "json")[0].id != info.id
    path = write_map(tmp_path / "m.h5", small_map())
    assert store.add_map_file(path, "hdf5")[0].id == info.id
    loaded = store.load_map(info.id)
    np.testing.assert_array_equal(loaded.layer("elevation"), small_map().layer("elevation"))
    store.delete_map(info.id)
    with pytest.raises(NotFound):
        store.get_map(info.id)
    assert not store.map_path(info.id).exists()


def test_datasets_are_validated_run_files(store, tmp_path, sim_run_files):
    source = sim_run_files["spot"][0]
    upload = store.temp_file(".h5")
    upload.write_bytes(source.read_bytes())
    info, created = store.add_dataset(upload, "spot.h5")
    assert created and info.id == hashlib.sha256(source.read_bytes()).hexdigest()
    assert info.robot == "spot" and info.cost_methods == ["angle", "traversable"] and info.poses > 0
    assert store.load_run(info.id).robot == "spot"
    duplicate = store.temp_file(".h5")
    duplicate.write_bytes(source.read_bytes())
    assert store.add_dataset(duplicate)[1] is False and not duplicate.exists()
    map_only = write_map(store.temp_file(".h5"), small_map())
    with pytest.raises(FormatError, match="not a Terrex run file|format"):
        store.add_dataset(map_only)
    pickled = store.temp_file(".h5")
    pickled.write_bytes(pickle.dumps({"x": 1}))
    with pytest.raises(FormatError, match="pickle"):
        store.add_dataset(pickled)
    store.delete_dataset(info.id)
    assert store.list_datasets() == []


@pytest.mark.parametrize("text, expected", [("spot", ModelRef("spot", "latest")), ("spot@3", ModelRef("spot", "3")),
                                            ("spot@007", ModelRef("spot", "7")), ("a.b-c@prod", ModelRef("a.b-c", "prod"))])
def test_refs_parse(text, expected):
    assert parse_ref(text) == expected


@pytest.mark.parametrize("text", ["spot@", "spot@0", "@1", "a b", "spot@1x!", "", "x@y@z"])
def test_bad_refs_are_clear_errors(text):
    with pytest.raises(TerrexError, match="invalid"):
        parse_ref(text)


def test_model_versions_are_immutable_and_never_reused(store, model_dirs):
    folder = model_dirs["spot"]
    first = store.add_model_version("spot", folder)
    second = store.add_model_version("spot", folder, job="j1")
    assert (first.version, second.version) == (1, 2) and second.card["version"] == 2
    assert str(store.resolve("spot")) == "spot@2" and str(store.resolve("spot@1")) == "spot@1"
    with pytest.raises(NotFound):
        store.resolve("spot@default")
    alias = store.set_alias("spot", "default", 1)
    assert alias.to_dict() == {"name": "spot", "alias": "default", "version": 1, "ref": "spot@1"}
    assert str(store.resolve("spot@default")) == "spot@1"
    assert store.get_robot("spot").default_model_resolved == "spot@1"
    assert store.model_made_by("j1").version == 2 and store.model_made_by("j2") is None
    _, stored = store.model_dir("spot@1")
    from costmodel import load_model
    assert load_model(stored).card["name"] == "spot"  # the stored card loads with registry fields
    with pytest.raises(Conflict, match="default model of robot.*spot"):
        store.delete_model_version("spot", 1)  # robot spot's default (spot@default) resolves to it
    store.delete_model_version("spot", 1, force=True)
    with pytest.raises(NotFound):
        store.resolve("spot@default")  # the alias went with its version
    assert store.add_model_version("spot", folder).version == 3
    store.delete_model("spot")  # no robot's default resolves to it any more
    assert store.list_models() == []
    assert store.add_model_version("spot", folder).version == 4


def test_what_a_robots_default_resolves_to_is_not_deleted_without_force(store, model_dirs):
    for _ in range(2):
        store.add_model_version("spot", model_dirs["spot"])
    store.set_alias("spot", "default", 1)
    store.set_alias("spot", "candidate", 2)
    for delete in (lambda **kw: store.delete_model("spot", **kw), lambda **kw: store.delete_alias("spot", "default", **kw),
                   lambda **kw: store.delete_model_version("spot", 1, **kw)):
        with pytest.raises(Conflict, match="spot"):
            delete()
    store.delete_model_version("spot", 2)  # not a default: its alias goes with it
    assert store.get_model("spot").aliases == {"default": 1}
    store.put_robot(ROBOTS["spot"], "spot")  # = spot@latest
    store.delete_alias("spot", "default")
    with pytest.raises(Conflict):
        store.delete_model_version("spot", 1)  # spot@latest resolves to it
    store.delete_model("spot", force=True)
    assert store.list_models() == [] and store.get_robot("spot").default_model_resolved is None


def test_a_locked_database_is_store_busy_and_leaves_no_file(tmp_path, sim_run_files):
    store = Store(tmp_path / "data", busy_timeout_s=0.2)
    holder = sqlite3.connect(store.db.path, isolation_level=None)
    holder.execute("BEGIN IMMEDIATE")  # another process's write transaction, as far as SQLite knows
    try:
        started = time.monotonic()
        with pytest.raises(StoreBusy, match="busy"):
            store.add_map(small_map(), "json")
        assert time.monotonic() - started < 2.0
        upload = store.temp_file(".h5")
        upload.write_bytes(sim_run_files["spot"][0].read_bytes())
        with pytest.raises(StoreBusy):
            store.add_dataset(upload)
    finally:
        holder.execute("ROLLBACK")
        holder.close()
    for folder in ("maps", "datasets"):
        assert not [p for p in (store.root / folder).rglob("*") if p.is_file()], folder
    info, created = store.add_map(small_map(), "json")
    assert created and store.map_path(info.id).exists()


def test_model_uploads_must_be_safetensors(store, model_dirs, tmp_path):
    folder = tmp_path / "evil"
    folder.mkdir()
    (folder / "card.json").write_bytes((model_dirs["spot"] / "card.json").read_bytes())
    (folder / "model.safetensors").write_bytes(pickle.dumps({"w": [1.0]}))
    with pytest.raises(FormatError, match="pickle"):
        store.add_model_version("evil", folder)
    (folder / "card.json").write_text('{"format": "terrex-model-card"}')
    (folder / "model.safetensors").write_bytes((model_dirs["spot"] / "model.safetensors").read_bytes())
    with pytest.raises(ModelError):
        store.add_model_version("evil", folder)
    assert store.list_models() == [] and not list(store.tmp.iterdir())


def scored(costs: np.ndarray, terrain):
    """``costs`` as the result of scoring ``terrain`` (what ``Store.add_costmap`` takes)."""
    from costmodel.model.costmaps import ScoredCostmap

    return ScoredCostmap(grid=terrain.geometry, shape=costs.shape, terrain=terrain, headings=1, heading="min",
                         layers={"mean": costs}, least={"mean": costs}, resampled_from=None, on_map_grid=True,
                         model="spot", robot="spot")


def test_costmap_cache_follows_maps_and_models(store, model_dirs):
    map_id = store.add_map(small_map(), "json")[0].id
    ref = ModelRef("spot", str(store.add_model_version("spot", model_dirs["spot"]).version))
    costs = np.full((3, 4), 2.5, dtype=np.float32)
    costs[1, 1] = np.nan
    info = store.add_costmap(map_id, ref, scored(costs, small_map()), seconds=0.1)
    assert info.id == Store.costmap_id(map_id, ref) and store.find_costmap(map_id, ref).id == info.id
    assert info.stats["unknown_fraction"] == pytest.approx(1 / 12) and info.stats["mean"] == 2.5
    np.testing.assert_array_equal(store.load_costmap(info.id), costs)
    # a layer file changed on disk is read only as what its record says: a header claiming
    # more is refused before anything of that size is allocated
    stored = store.costmap_path(info.id)
    kept = stored.read_bytes()
    np.save(stored, np.zeros((3, 5), dtype=np.float32))
    with pytest.raises(FormatError, match=r"its record says \(3, 4\)"):
        store.load_costmap(info.id)
    stored.write_bytes(kept)
    store.delete_model_version("spot", int(ref.tag))
    assert store.find_costmap(map_id, ref) is None and not store.costmap_path(info.id).exists()
    with pytest.raises(NotFound):
        store.add_costmap("0" * 64, ref, scored(costs, small_map()))


def oriented_with_p_stuck(terrain):
    """A two-bin costmap of ``terrain`` with σ and P(not traversable), every bin and the least
    cost kept (what a traversability model's ensemble stores)."""
    from costmodel.model.costmaps import ScoredCostmap

    rng = np.random.default_rng(3)
    bins = {name: rng.uniform(0.1, 0.9, size=(2, *terrain.shape)).astype(np.float32)
            for name in ("mean", "sigma", "p_stuck")}
    least = {name: values.min(axis=0) for name, values in bins.items()}
    return ScoredCostmap(grid=terrain.geometry, shape=terrain.shape, terrain=terrain, headings=2, heading="all",
                         layers=bins, least=least, resampled_from=None, on_map_grid=True, model="spot", robot="spot")


@pytest.mark.parametrize("remove", ["costmap", "map", "model version"])
def test_removing_a_costmap_leaves_none_of_its_layers(store, model_dirs, remove):
    """Every layer file (mean, σ, p_stuck; least cost and every heading bin) goes with the
    costmap, whichever delete removes it."""
    map_id = store.add_map(small_map(), "json")[0].id
    ref = ModelRef("spot", str(store.add_model_version("spot", model_dirs["spot"]).version))
    info = store.add_costmap(map_id, ref, oriented_with_p_stuck(small_map()))
    assert set(info.layers) == {"mean", "sigma", "p_stuck"}
    folder = store.costmap_path(info.id).parent
    assert len(list(folder.glob(f"{info.id}*"))) == 6
    assert store.load_costmap(info.id, "p_stuck", oriented=True).shape == (2, 3, 4)
    if remove == "costmap":
        store.delete_costmap(info.id)
    elif remove == "map":
        store.delete_map(map_id)
    else:
        store.delete_model_version("spot", int(ref.tag))
    assert list(folder.glob("*")) == [] and store.find_costmap(map_id, ref) is None


def test_robot_profiles_are_seeded_and_replaceable(store):
    from costmodel.io.profiles import profile_from_dict

    assert [r.name for r in store.list_robots()] == ["pioneer3at", "scarab2", "spot"]
    assert store.get_robot("spot").builtin and store.get_robot("spot").profile.window == 16
    husky = profile_from_dict("husky", {"window": "1.05m", "channels": ["elevation"], "cost_methods": ["slope"],
                                        "footprint": [0.99, 0.67], "window_frame": "robot", "window_ahead": 2})
    stored, created = store.put_robot(husky)
    assert created and not stored.builtin and stored.default_model == "husky@default"
    assert (stored.profile.window, stored.profile.window_frame, stored.profile.window_ahead) == (14, "robot", 2)
    updated, created = store.put_robot(husky, "husky-v2@3")
    assert not created and updated.default_model == "husky-v2@3"
    with pytest.raises(TerrexError, match="invalid"):
        store.put_robot(husky, "no such@ref")


def test_everything_survives_a_reopen(tmp_path, model_dirs):
    store = Store(tmp_path / "data")
    map_id = store.add_map(small_map(), "json")[0].id
    store.add_model_version("spot", model_dirs["spot"])
    leftover = store.temp_file(".h5")
    store.db.close()
    reopened = Store(tmp_path / "data")
    assert reopened.get_map(map_id).id == map_id and str(reopened.resolve("spot")) == "spot@1"
    assert leftover.exists()
    reopened.clean_tmp()
    assert not leftover.exists()
    assert reopened.db.one("PRAGMA journal_mode")[0] == "wal"


def test_no_two_repositories_define_one_name():
    """Store combines its repositories as mixins: a name two of them defined would shadow one."""
    from app.store.base import Repository

    repositories = [cls for cls in Store.__mro__ if issubclass(cls, Repository) and cls not in (Store, Repository)]
    assert len(repositories) == 5
    names = [name for cls in repositories for name in vars(cls) if not name.startswith("__")]
    assert sorted(name for name in set(names) if names.count(name) > 1) == []
