"""``POST /v1/plans`` through the shortcut (app/service/plan_shortcut.py) answers as FastAPI's
route does: the same plans, binary answers, problem details and metrics. In process, as ASGI
calls (no server): a query string the route ignores sends the same request to the route."""

from __future__ import annotations

import asyncio
import json

import httpx
import numpy as np
import pytest

from app.refs import BuiltinRef
from app.service import plan_shortcut
from app.service.app import create_app
from app.service.settings import Settings
from app.store import Store
from costmodel.core.terrain_map import TerrainMap
from costmodel.model.costmaps import ScoredCostmap

SIZE = 48
RESOLUTION = 0.075
ROUTE = "/v1/plans?via=route"  # (a parameter the route does not declare: it is ignored there)


@pytest.fixture(scope="module")
def stored(tmp_path_factory) -> tuple[Settings, str]:
    """Settings over a data folder holding one 48² costmap (no cost-to-go field cache: a repeated
    plan searches again, so its answer is the first's), and the costmap's id."""
    data = tmp_path_factory.mktemp("shortcut") / "data"
    store = Store(data)
    terrain = TerrainMap(layers={"elevation": np.zeros((SIZE, SIZE), dtype=np.float32)}, resolution=RESOLUTION)
    costs = np.random.default_rng(3).uniform(1.0, 5.0, (SIZE, SIZE)).astype(np.float32)
    costs[10:40, 24] = np.inf  # a wall with a way round
    map_id = store.add_map(terrain, "json")[0].id
    layers = {"mean": costs}
    record = store.add_costmap(map_id, BuiltinRef("builtin:geometric", "spot"),
                               ScoredCostmap(grid=terrain.geometry, shape=terrain.shape, terrain=terrain, headings=1,
                                             heading="min", layers=layers, least=layers, resampled_from=None,
                                             on_map_grid=True, model="builtin:geometric", robot="spot"), seconds=0.01)
    return Settings.from_env(data_dir=data, seed=False, field_cache_bytes=0), record.id


def exchange(settings: Settings, requests: list[dict]) -> tuple[list[httpx.Response], str, int]:
    """``requests`` (httpx.Client.request keywords) to a fresh app in turn; their answers, the
    app's metrics text, and how many of them the shortcut served."""
    served = []
    serve = plan_shortcut.serve_plan

    async def counted(*args):
        served.append(1)
        return await serve(*args)

    async def run() -> tuple[list[httpx.Response], str]:
        app = create_app(settings)
        transport = httpx.ASGITransport(app=app)
        async with httpx.AsyncClient(transport=transport, base_url="http://test") as client:
            answers = [await client.request(**request) for request in requests]
            metrics = (await client.get("/metrics")).text
        app.state.context.work.shutdown()
        return answers, metrics

    plan_shortcut.serve_plan = counted
    try:
        answers, metrics = asyncio.run(run())
    finally:
        plan_shortcut.serve_plan = serve
    return answers, metrics, len(served)


def without_seconds(plan: dict) -> dict:
    return {**plan, "stats": {name: value for name, value in plan["stats"].items() if name != "seconds"}}


def both_ways(settings: Settings, **request) -> tuple[httpx.Response, httpx.Response]:
    """``request`` to ``/v1/plans`` as it is (the shortcut's) and with the query string (the route's)."""
    (short, routed), _, served = exchange(settings, [{"method": "POST", "url": "/v1/plans", **request},
                                                     {"method": "POST", "url": ROUTE, **request}])
    assert served == 1
    return short, routed


def test_a_plan_and_its_binary_answer_are_the_routes(stored):
    settings, costmap_id = stored
    body = {"costmap_id": costmap_id, "start": {"x": 0.3, "y": 1.8}, "goal": {"x": 3.3, "y": 1.9}}
    short, routed = both_ways(settings, json=body)
    assert short.status_code == routed.status_code == 200
    assert short.headers["content-type"] == routed.headers["content-type"] == "application/json"
    assert short.json()["found"] and without_seconds(short.json()) == without_seconds(routed.json())
    short, routed = both_ways(settings, json=body, headers={"Accept": "application/x-npy"})
    assert short.status_code == routed.status_code == 200 and short.headers["content-type"] == "application/x-npy"
    assert short.content == routed.content  # the poses, byte for byte
    head, routed_head = (json.loads(answer.headers["terrex-plan"]) for answer in (short, routed))
    assert without_seconds(head) == without_seconds(routed_head)


@pytest.mark.parametrize("request_", [
    {"json": {"costmap_id": "0" * 64, "start": {"x": 0.3, "y": 0.3}, "goal": {"x": 1.0, "y": 1.0}}},  # 404
    {"json": {"start": 1}},                                                                        # 422: schema
    {"content": b'{"costmap_id": ', "headers": {"Content-Type": "application/json"}},              # 422: not JSON
    {"json": {"costmap_id": "c", "start": {"x": 0.3, "y": 0.3}, "goal": {"x": 1.0, "y": 1.0}, "method": "nope"}},
    {"content": b"plan", "headers": {"Content-Type": "text/plain"}},                               # 415: the route's
])
def test_errors_are_the_routes_problem_details_byte_for_byte(stored, request_):
    (short, routed), _, served = exchange(stored[0], [{"method": "POST", "url": "/v1/plans", **request_},
                                                      {"method": "POST", "url": ROUTE, **request_}])
    assert served == (0 if request_.get("headers", {}).get("Content-Type") == "text/plain" else 1)
    assert 400 <= short.status_code < 500 and short.status_code == routed.status_code
    assert short.headers["content-type"] == routed.headers["content-type"] == "application/problem+json"
    assert short.content == routed.content


def test_an_off_map_start_is_the_routes_422(stored):
    settings, costmap_id = stored
    short, routed = both_ways(settings, json={"costmap_id": costmap_id, "start": {"x": -5.0, "y": 0.3},
                                              "goal": {"x": 1.0, "y": 1.0}})
    assert short.status_code == routed.status_code == 422 and short.content == routed.content


def test_shortcut_plans_are_counted_under_the_routes_template(stored):
    settings, costmap_id = stored
    body = {"costmap_id": costmap_id, "start": {"x": 0.3, "y": 0.3}, "goal": {"x": 1.0, "y": 1.0}}
    answers, metrics, served = exchange(settings, [{"method": "POST", "url": "/v1/plans", "json": body}] * 3)
    assert served == 3 and all(answer.status_code == 200 for answer in answers)
    assert 'terrex_http_requests_total{method="POST",route="/v1/plans",status="200"} 3.0' in metrics
