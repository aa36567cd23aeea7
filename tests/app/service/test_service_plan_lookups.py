"""A plan's store look-ups (app/service/workflows/planning.py ``targets_of``) are kept while the
database is unchanged: a repeated request reads no record again, and any write — a costmap
deleted, or computed again under its id — is seen by the next plan; a refusal is never kept."""

from __future__ import annotations

from types import SimpleNamespace

import numpy as np
import pytest

from app.refs import BuiltinRef
from app.service.plan_answers import query_of
from app.service.schemas import PlanIn
from app.service.workflows.planning import targets_of
from app.store import NotFound, Store
from costmodel.core.errors import TerrexError
from costmodel.core.terrain_map import TerrainMap
from costmodel.model.costmaps import ScoredCostmap

SIZE = 16


def add_costmap(store: Store, value: float) -> str:
    """A 16² geometric costmap of ``value`` on a new flat map; its id."""
    terrain = TerrainMap(layers={"elevation": np.zeros((SIZE, SIZE), dtype=np.float32)}, resolution=0.1)
    layers = {"mean": np.full((SIZE, SIZE), value, dtype=np.float32)}
    map_id = store.add_map(terrain, "json")[0].id
    return store.add_costmap(map_id, BuiltinRef("builtin:geometric", "spot"),
                             ScoredCostmap(grid=terrain.geometry, shape=terrain.shape, terrain=terrain, headings=1,
                                           heading="min", layers=layers, least=layers, resampled_from=None,
                                           on_map_grid=True, model="builtin:geometric", robot="spot"),
                             seconds=0.01).id


def plan_body(costmap_id: str, **options) -> PlanIn:
    return PlanIn.model_validate({"costmap_id": costmap_id, "start": {"x": 0.05, "y": 0.05},
                                  "goal": {"x": 1.0, "y": 1.0}, **options})


def looked_up(ctx, body: PlanIn, statements: list[str]):
    """``targets_of`` of ``body`` and the SQL statements it ran."""
    statements.clear()
    targets = targets_of(ctx, body, query_of(body))
    return targets, list(statements)


@pytest.fixture
def store(tmp_path) -> Store:
    return Store(tmp_path / "data")


def traced(store: Store) -> list[str]:
    statements: list[str] = []
    store.db._connection().set_trace_callback(statements.append)  # (this thread's connection: the test's)
    return statements


def test_a_repeated_plan_reads_no_record_again(store):
    costmap_id = add_costmap(store, 2.0)
    ctx, statements = SimpleNamespace(store=store), traced(store)
    body = plan_body(costmap_id)
    first, first_sql = looked_up(ctx, body, statements)
    again, again_sql = looked_up(ctx, body, statements)
    assert [target.costmap.id for target in first] == [costmap_id] and again == first
    assert any("FROM costmaps" in sql for sql in first_sql)
    assert again_sql == ["PRAGMA data_version"]


def test_a_write_is_seen_by_the_next_plan(store):
    costmap_id = add_costmap(store, 2.0)
    ctx, statements = SimpleNamespace(store=store), traced(store)
    body = plan_body(costmap_id)
    created = looked_up(ctx, body, statements)[0][0].costmap.created
    store.delete_costmap(costmap_id)
    with pytest.raises(NotFound):
        looked_up(ctx, body, statements)
    assert add_costmap(store, 3.0) == costmap_id  # the same map and model: the same id, computed again
    again = looked_up(ctx, body, statements)[0][0].costmap
    assert again.id == costmap_id and again.created >= created
    assert any("FROM costmaps" in sql for sql in statements)


def test_a_refusal_is_not_kept_and_the_options_it_reads_are_in_the_key(store):
    costmap_id = add_costmap(store, 2.0)
    ctx, statements = SimpleNamespace(store=store), traced(store)
    assert looked_up(ctx, plan_body(costmap_id), statements)[0][0].sigma_path is None
    for _ in range(2):  # risk > 0 needs a σ layer this costmap lacks: a 422 each time, not a kept target
        with pytest.raises(TerrexError, match="needs σ"):
            looked_up(ctx, plan_body(costmap_id, risk=1.0), statements)
    with pytest.raises(TerrexError, match="p_stuck"):
        looked_up(ctx, plan_body(costmap_id, p_max=0.5), statements)
