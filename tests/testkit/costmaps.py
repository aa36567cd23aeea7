"""Costmap records written straight into a store, as a model that outputs the given layers
(``mean``, ``p_stuck``, ...) would store them: for the service tests of layers no shipped model
gives on demand."""

from __future__ import annotations

import numpy as np

from app.refs import BuiltinRef
from app.store import Store
from costmodel.core.terrain_map import TerrainMap
from costmodel.model.costmaps import ScoredCostmap


def stored_costmap(store: Store, map_id: str, robot: str, values: dict[str, np.ndarray], resolution: float) -> str:
    """The id of a costmap record of ``map_id`` with layers ``values`` ([H, W] each, on a flat
    map of ``resolution`` m), stored under ``builtin:geometric`` for ``robot``."""
    terrain = TerrainMap(layers={"elevation": np.zeros(values["mean"].shape, dtype=np.float32)}, resolution=resolution)
    scored = ScoredCostmap(grid=terrain.geometry, shape=terrain.shape, terrain=terrain, headings=1, heading="min",
                           layers=values, least=values, resampled_from=None, on_map_grid=True,
                           model="builtin:geometric", robot=robot)
    return store.add_costmap(map_id, BuiltinRef("builtin:geometric", robot), scored, seconds=0.01).id


def store_with_p_stuck(data, costs: np.ndarray, p_stuck: np.ndarray, resolution: float, *,
                       ground: float = 0.0) -> tuple[str, dict[str, str]]:
    """The store at ``data`` (a running server's too: the store is shared between processes, as
    with its workers and the CLI) with a flat map at height ``ground`` (m: maps of the same shape
    on one server need their own) and two costmaps of it: ``"with"`` (Spot's: ``costs`` and the
    ``p_stuck`` layer) and ``"without"`` (Scarab II's: ``costs`` alone). (map id, ids)."""
    store = Store(data)
    map_id = store.add_map(TerrainMap(layers={"elevation": np.full(costs.shape, ground, dtype=np.float32)},
                                      resolution=resolution), "json")[0].id
    ids = {"with": stored_costmap(store, map_id, "spot", {"mean": costs, "p_stuck": p_stuck}, resolution),
           "without": stored_costmap(store, map_id, "scarab2", {"mean": costs}, resolution)}
    store.db.close()   # the server has the store open itself
    return map_id, ids
